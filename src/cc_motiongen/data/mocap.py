"""BVH motion capture -> 25-channel motion latents: a reference upstream encoder.

The encoding (``docs/inputs.md`` states it as the contract other encoders must meet):

1. parse the BVH hierarchy (offsets, channel order, any Euler order) and the frames;
2. forward kinematics of every joint and end site; units to metres (``detect_unit_scale``: the
   unit that makes the rest pose closest to a 1.7 m person; CMU's "1/0.45 inch" unit is one of
   the candidates), root position relative to the take's first frame;
3. low-pass every joint path and the root orientation (Gaussian, sigma ``SMOOTH_S``) before
   resampling to ``fps`` and before any difference, so mocap jitter does not become jerk;
4. channels: root position; velocity and acceleration by the contract's derivative; root
   orientation quaternion (w, x, y, z), sign-continuous; angular velocity from it; tension =
   mean over end effectors of (distance to the root) / (length of the bone chain to it), in
   [0, 1]; momentum = mean over joints of |v|^2 / 2 (kinetic energy per kilogram, m^2/s^2);
   curvature of the root path; stability = 1 / (1 + (d / STABILITY_SCALE_M)^2), d the floor
   distance of the centre of mass (mean joint) from the support (the feet near the floor);
   phase from kinematic beats (local minima of the mean joint speed) or from music beats.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from cc_motiongen.config import AudioConfig
from cc_motiongen.contract import sign_continuous, time_derivative
from cc_motiongen.data.bvh import (
    BvhTake,
    detect_unit_scale,
    forward_kinematics,
    parse_bvh,
    rest_pose,
)
from cc_motiongen.data.features import (
    BEAT_EDGE_S,
    PhraseSpan,
    SongAnalysis,
    slice_features,
    split_beats,
    track_id_from_path,
)
from cc_motiongen.data.latents import assemble_latent, phase_from_beats, quat_normalize
from cc_motiongen.data.retarget import mirror_cmu, to_cmu
from cc_motiongen.data.retime import BeatWarp, beat_warp
from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.errors import DataError
from cc_motiongen.types import AudioFeatures

SMOOTH_S = 1.0 / 30.0  # Gaussian sigma of the low-pass before resampling and differencing
STABILITY_SCALE_M = 0.15
SUPPORT_BAND_M = 0.03  # feet within a few cm of the lowest one carry the weight
KINEMATIC_SMOOTH_S = 0.08
MIN_BEAT_GAP_S = 0.25  # kinematic beats closer than this (240 bpm) are one beat
BEAT_PROMINENCE = 0.1  # x std of the smoothed speed
FALLBACK_TEMPO = 120.0  # phase tempo when a take has fewer than two kinematic beats
MIN_PHRASE_FRAMES = 4  # the sanity checker's third difference needs four frames
BEAT_SNAP_S = 0.5 / 30.0  # a beat this far before a snapped phrase start still belongs to it
MIN_TEMPO, MAX_TEMPO = 20.0, 400.0  # the metadata schema's tempo range


# ---------------------------------------------------------------- signals of a take


@dataclass(frozen=True)
class TakeSignals:
    """A take resampled to ``fps`` after low-pass filtering; times from the first frame."""

    times: np.ndarray  # (F,)
    position: np.ndarray  # (F, 3) root, metres, relative to the first frame
    quaternion: np.ndarray  # (F, 4)
    tension: np.ndarray  # (F,)
    momentum: np.ndarray  # (F,)
    stability: np.ndarray  # (F,)
    mean_speed: np.ndarray  # (F,) mean joint speed, m/s (for kinematic beats)
    fps: float
    joints: np.ndarray  # (F, J, 3) world joints and end sites, metres (after the low-pass)


def _chain_lengths(take: BvhTake) -> np.ndarray:
    """``(J,)`` length of the bone chain from the root to each joint, file units."""
    lengths = np.zeros(len(take.joints))
    for j, joint in enumerate(take.joints):
        if joint.parent >= 0:
            lengths[j] = lengths[joint.parent] + np.linalg.norm(joint.offset)
    return lengths


def _smooth_resample(x: np.ndarray, src_fps: float, times: np.ndarray) -> np.ndarray:
    """Gaussian low-pass along axis 0, then linear resampling at ``times`` (seconds)."""
    smooth = gaussian_filter1d(x, SMOOTH_S * src_fps, axis=0, mode="nearest")
    src = np.arange(x.shape[0]) / src_fps
    flat = smooth.reshape(x.shape[0], -1)
    out = np.stack([np.interp(times, src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape((times.size, *x.shape[1:]))


def _stability(joints: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """``(F,)`` 1 / (1 + (d / scale)^2), d = floor distance of the mean joint from the support."""
    com = joints.mean(axis=1)
    feet = joints[:, lower]  # (F, K, 3)
    height = feet[..., 1] - feet[..., 1].min(axis=1, keepdims=True)
    weight = np.exp(-height / SUPPORT_BAND_M)
    support = (feet * weight[..., None]).sum(axis=1) / weight.sum(axis=1, keepdims=True)
    d = np.linalg.norm((com - support)[:, [0, 2]], axis=1)
    return 1.0 / (1.0 + (d / STABILITY_SCALE_M) ** 2)


def take_signals(
    take: BvhTake, fps: float, unit_scale: float | None = None, warp: BeatWarp | None = None
) -> TakeSignals:
    """Everything the latent needs, at ``fps``, from a parsed take; with ``warp``, the take
    played through it (frame time ``u`` shows the take at ``warp.take_time(u)``)."""
    scale = unit_scale or detect_unit_scale(take)
    joints, root_q = forward_kinematics(take, scale)
    last = (take.frames.shape[0] - 1) * take.frame_time
    end = take.duration if warp is None else warp.output_time(last)
    times = np.arange(int(np.floor(end * fps - 1e-9)) + 1) / fps
    shown = times if warp is None else np.clip(warp.take_time(times), 0.0, last)
    keep = shown <= last
    times, shown = times[keep], shown[keep]
    joints = _smooth_resample(joints, take.fps, shown)
    quat = quat_normalize(
        _smooth_resample(sign_continuous(np.asarray(root_q, np.float64)), take.fps, shown)
    )
    is_end = np.array([j.end_site for j in take.joints])
    chain = _chain_lengths(take) * scale
    reach = np.linalg.norm(joints - joints[:, :1], axis=2)  # (F, J)
    tension = np.clip(reach[:, is_end] / np.maximum(chain[is_end], 1e-9), 0, 1).mean(axis=1)
    speed2 = np.sum(
        time_derivative(joints.reshape(times.size, -1), fps).reshape(joints.shape) ** 2, 2
    )
    lower = lower_joints(take)
    return TakeSignals(
        times=times,
        position=joints[:, 0] - joints[0, 0],
        quaternion=quat,
        tension=tension,
        momentum=0.5 * speed2.mean(axis=1),
        stability=_stability(joints, lower),
        mean_speed=np.sqrt(speed2).mean(axis=1),
        fps=fps,
        joints=joints,
    )


def kinematic_beats(signals: TakeSignals) -> np.ndarray:
    """Times (s) of local minima of the smoothed mean joint speed, at least 0.25 s apart."""
    speed = gaussian_filter1d(signals.mean_speed, KINEMATIC_SMOOTH_S * signals.fps)
    distance = max(1, round(MIN_BEAT_GAP_S * signals.fps))
    low, _ = find_peaks(-speed, distance=distance, prominence=BEAT_PROMINENCE * speed.std())
    return signals.times[low]


# ---------------------------------------------------------------- phrases and writing


@dataclass(frozen=True)
class EncodedPhrase:
    """One phrase of an encoded take: its span (take time), latent and, when paired, audio."""

    span: PhraseSpan
    motion: np.ndarray  # (F, 25) float32
    audio: AudioFeatures | None


def phase_beats(signals: TakeSignals) -> np.ndarray:
    """Kinematic beats, or an even 120 bpm grid when a take has fewer than two."""
    beats = kinematic_beats(signals)
    if beats.size >= 2:
        return beats
    return np.arange(0.0, signals.times[-1] + 1.0, 60.0 / FALLBACK_TEMPO)


def _snap(span: PhraseSpan, fps: float, last: float) -> tuple[int, int]:
    """Motion frame range ``[first, stop)`` of a span, edges snapped to the frame grid."""
    first = round(span.start_time * fps)
    stop = round(min(span.end_time, last) * fps)
    return first, stop


def _phrase(
    signals: TakeSignals,
    span: PhraseSpan,
    beats: np.ndarray,
    audio: AudioFeatures | None,
    offset: float,
) -> EncodedPhrase | None:
    """The latent of one span (None when it has fewer than MIN_PHRASE_FRAMES frames)."""
    first, stop = _snap(span, signals.fps, signals.times[-1] + 0.5 / signals.fps)
    stop = min(stop, signals.times.size)
    if stop - first < MIN_PHRASE_FRAMES:
        return None
    cut = slice(first, stop)
    times = signals.times[cut]
    start, end = first / signals.fps, stop / signals.fps
    phase = phase_from_beats(times, beats)
    motion = assemble_latent(
        signals.position[cut],
        signals.quaternion[cut],
        signals.tension[cut],
        signals.momentum[cut],
        signals.stability[cut],
        phase,
        signals.fps,
    )
    inside = beats[(beats >= start - BEAT_SNAP_S) & (beats < end - BEAT_EDGE_S)]
    cycles = np.unwrap(phase * 2 * np.pi) / (2 * np.pi)
    tempo = 60.0 * float(np.polyfit(times, cycles, 1)[0])  # as the sanity checker fits it
    clipped = replace(
        span,
        start_time=start,
        end_time=end,
        beat_times=np.clip(inside - start, 0.0, end - start),
        tempo=float(np.clip(tempo, MIN_TEMPO, MAX_TEMPO)),
    )
    if audio is not None:
        audio = slice_features(audio, start + offset, end + offset)
    return EncodedPhrase(clipped, motion, audio)


def encode_take(
    take: BvhTake,
    *,
    fps: float,
    audio: AudioConfig,
    song: SongAnalysis | None = None,
    offset: float = 0.0,
    unit_scale: float | None = None,
    bars_per_phrase: int | None = None,
    retime: bool = False,
) -> list[EncodedPhrase]:
    """Encode a take into phrases: kinematic bars, or the song's phrases when ``song`` is given
    (take time t plays at song time ``t + offset``). ``retime`` (with a song) plays the take
    through :func:`~cc_motiongen.data.retime.beat_warp` first, so its kinematic beats fall on
    the song's beats; without it the take keeps its own timing (a recording it was danced to)."""
    signals = take_signals(take, fps, unit_scale)
    if retime and song is not None:
        warp = beat_warp(kinematic_beats(signals), song.beat_times - offset)
        signals = take_signals(take, fps, unit_scale, warp)
    duration = signals.times[-1] + 1.0 / fps
    bars = bars_per_phrase or audio.bars_per_phrase
    if song is None:
        beats = phase_beats(signals)
        tempo = 60.0 / float(np.median(np.diff(beats)))
        spans = split_beats(
            beats,
            0,
            duration,
            tempo=tempo,
            beats_per_bar=audio.beats_per_bar,
            bars_per_phrase=bars,
            min_phrase_s=audio.min_phrase_s,
        )
        features = None
    else:
        beats = song.beat_times - offset
        spans = _song_spans(song, bars, audio.min_phrase_s, offset, duration)
        features = song.features
    encoded = [_phrase(signals, span, beats, features, offset) for span in spans]
    return [e for e in encoded if e is not None]


def _song_spans(
    song: SongAnalysis, bars: int, min_phrase_s: float, offset: float, duration: float
) -> list[PhraseSpan]:
    """Phrases (take time) of the stretch where take and song overlap, cut every N bars from
    the first downbeat in it, as ``featurize`` cuts a song."""
    low, high = max(0.0, -offset), min(duration, song.duration - offset)
    if high - low < min_phrase_s:
        raise DataError(
            "the take and the song do not overlap",
            key="offset",
            expected=f"overlap >= {min_phrase_s} s",
            found=f"{max(high - low, 0):.3f} s",
        )
    beats = song.beat_times - offset
    keep = np.flatnonzero((beats >= low) & (beats < high))
    local = beats[keep] - low
    downbeat = int((song.downbeat_index - keep[0]) % song.beats_per_bar) if keep.size else 0
    spans = split_beats(
        local,
        downbeat,
        high - low,
        tempo=song.tempo,
        beats_per_bar=song.beats_per_bar,
        bars_per_phrase=bars,
        min_phrase_s=min_phrase_s,
    )
    return [replace(s, start_time=s.start_time + low, end_time=s.end_time + low) for s in spans]


def record_of(phrase: EncodedPhrase) -> PhraseRecord:
    """The writer's record of an encoded phrase."""
    span = phrase.span
    return PhraseRecord(
        phrase_id=span.phrase_id,
        start_time=span.start_time,
        end_time=span.end_time,
        num_bars=span.num_bars,
        audio=phrase.audio,
        motion=phrase.motion,
        beat_times=span.beat_times,
        tempo=span.tempo,
    )


def read_take(
    path: str | Path, fps: float, skeleton: str = "auto", unit_scale: float | None = None
) -> tuple[BvhTake, float | None]:
    """A BVH file on the CMU skeleton (checked as read, then retargeted through its joint map,
    ``data/retarget.py``) and the unit scale to read it with."""
    return to_cmu(check_take(parse_bvh(path), fps), skeleton, unit_scale)


def lower_joints(take: BvhTake) -> np.ndarray:
    """``(J,)`` mask of the joints that stand below the root in the rest pose (legs, feet):
    the support the stability channel measures against."""
    rest = rest_pose(take)
    return rest[:, 1] < rest[0, 1] - 0.5 * (rest[0, 1] - rest[:, 1].min())


def check_take(take: BvhTake, fps: float) -> BvhTake:
    """A take the encoder can read: enough frames at ``fps`` for one phrase, and a skeleton
    with joints below its root. Errors name the file."""
    frames = int(np.floor((take.frames.shape[0] - 1) * take.frame_time * fps + 1e-9)) + 1
    if frames < MIN_PHRASE_FRAMES:
        raise DataError(
            "the take is too short to encode",
            file=take.source,
            expected=f">= {MIN_PHRASE_FRAMES} frames at {fps:g} fps",
            found=f"{take.frames.shape[0]} frames in the file, {frames} at {fps:g} fps",
        )
    if not lower_joints(take).any():
        names = ", ".join(j.name for j in take.joints[:6])
        raise DataError(
            "the skeleton has no joints below its root (legs and feet), which "
            "the stability channel stands on",
            file=take.source,
            expected="a full-body skeleton (e.g. the CMU hierarchy)",
            found=f"{len(take.joints)} joints: {names}",
        )
    return take


def encode_bvh(
    path: str | Path,
    out: str | Path,
    *,
    audio: AudioConfig,
    fps: float = 30.0,
    song: SongAnalysis | None = None,
    offset: float = 0.0,
    unit_scale: float | None = None,
    bars_per_phrase: int | None = None,
    track_id: str | None = None,
    skeleton: str = "auto",
    mirrored: bool = False,
    retime: bool = False,
    read: tuple[BvhTake, float | None] | None = None,
) -> Path:
    """Encode one BVH file (any humanoid skeleton with a joint map) and write it as a track
    (with audio when ``song`` is given); ``mirrored``: its left-right reflection, as the track
    ``<id>_mirror``. ``read``: what :func:`read_take` gave for ``path`` at ``fps`` (a take
    re-timed to many songs is parsed and retargeted once)."""
    take, unit_scale = read if read is not None else read_take(path, fps, skeleton, unit_scale)
    track_id = track_id or track_id_from_path(path)
    if mirrored:
        take, track_id = mirror_cmu(take), f"{track_id}_mirror"
    phrases = encode_take(
        take,
        fps=fps,
        audio=audio,
        song=song,
        offset=offset,
        unit_scale=unit_scale,
        bars_per_phrase=bars_per_phrase,
        retime=retime,
    )
    if not phrases:
        raise DataError("take is too short for one phrase", file=path, found=f"{take.duration} s")
    records = [record_of(e) for e in phrases]
    tempo = song.tempo if song is not None else float(np.median([e.span.tempo for e in phrases]))
    return write_track(
        out,
        track_id,
        records,
        tempo=tempo,
        audio_fps=audio.fps if song is not None else None,
        motion_fps=fps,
        style="mocap",
    )
