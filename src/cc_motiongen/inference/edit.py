"""``generate --edit``: regenerate a stretch of an earlier song, keep the rest bit for bit.

The stretch is frames ``round(from * fps) <= f < round(to * fps)`` of the earlier result's
``best.npy``. It is drawn as one window: the stretch plus ``sampling.overlap_frames`` known
frames on each side (more when the window would be shorter than a phrase), on the same
machinery as the song loop: inpainting (the known frames, and the held channel groups
``--keep-channels`` inside the stretch, fixed at every DDIM step) and, for a context model, the
history of the phrases before the stretch (``song_context``). ``--path FILE`` holds a root path
``(F, 3)`` (the stretch's frames, or the whole song's): position is then the path and velocity
and acceleration are its derivatives, so the three stay coherent.

Candidates are drawn, checked and ranked by :meth:`SpeculativeSampler.generate` on the window;
each is spliced into the song (only the stretch replaced, cross-faded from the earlier motion
over its first and last ``RAMP_FRAMES`` frames, as inpainting by replacement leaves a small step
at the mask's edge; held channels restored) and the first
in rank order whose whole spliced song passes the sanity checks is kept (else the top one).
The song is never refined as a whole (that would move frames outside the stretch).
:func:`seam_jumps` measures the continuity at both seams.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cc_motiongen.config import SamplingConfig
from cc_motiongen.contract import time_derivative
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import SongAnalysis
from cc_motiongen.data.floor_frame import FloorFrame, frame_at, from_floor, to_floor
from cc_motiongen.errors import ConfigError, DataError
from cc_motiongen.inference.inpaint import edit_inpaint
from cc_motiongen.inference.sampler import MIN_FRAMES, SpeculativeSampler
from cc_motiongen.inference.song import song_context, song_spans
from cc_motiongen.output.folder import ReportData
from cc_motiongen.output.record import EditRecord, InputRecord, SeamJump
from cc_motiongen.results import GenerationResult, Verdict
from cc_motiongen.types import AudioCondition, Candidate, MotionDim

RAMP_FRAMES = 24  # cross-fade inside the stretch at each seam (fewer in a short stretch)
HELD_EDGE = 2  # frames at each end of the stretch kept as they were (derivatives reach 2 in)


@dataclass(frozen=True)
class EditRequest:
    """What ``--edit PREVIOUS --from S --to E [--keep-channels ...] [--path FILE]`` asks."""

    source: Path
    start_s: float
    end_s: float
    keep_channels: tuple[str, ...] = ()
    path: Path | None = None


@dataclass(frozen=True)
class EditResult:
    result: GenerationResult  # the whole edited song as one candidate
    condition: AudioCondition  # the whole song's
    record: EditRecord  # result.json's "edit" entry


def song_frames(analysis: SongAnalysis, fps: float) -> int:
    """The motion frames of the whole song at ``fps`` (as ``generate --audio`` draws them)."""
    return max(round(analysis.duration * fps), MIN_FRAMES)


def check_previous_song(previous: ReportData, source: Path, song: InputRecord) -> None:
    """Refuse an earlier result that is not of this song (``song``: the new run's ``input``
    record: path and SHA-256; the hash decides, the path when the earlier one has none) or
    that holds non-finite frames. The folder was checked against its manifest when read."""
    given = previous.input
    where = source / "result.json"
    if given.audio_sha256 is not None and given.audio_sha256 != song.audio_sha256:
        raise DataError(
            "the earlier result is of another song (its content differs)",
            file=where,
            key="input.audio_sha256",
            expected=song.audio_sha256,
            found=given.audio_sha256,
        )
    if given.audio_sha256 is None and not _same_path(given.audio, song.audio):
        raise DataError(
            "the earlier result is of another song (or records none)",
            file=where,
            key="input.audio",
            expected=song.audio,
            found=given.audio,
        )
    bad = np.flatnonzero(~np.isfinite(previous.best).all(axis=1))
    if bad.size:
        raise DataError(
            "the earlier result has non-finite frames",
            file=source / "best.npy",
            expected="finite values",
            found=f"{bad.size} frames, first {int(bad[0])}",
        )


def check_previous_grid(
    previous: ReportData, source: Path, fps: float, analysis: SongAnalysis
) -> None:
    """Refuse an earlier result at another frame rate than the model's, or of another length
    than this song's at that rate."""
    if previous.fps != fps:
        raise DataError(
            "the earlier result is at another frame rate than this model's",
            file=source / "result.json",
            key="fps",
            expected=fps,
            found=previous.fps,
        )
    total = song_frames(analysis, fps)
    if previous.best.shape[0] != total:
        raise DataError(
            "the earlier result is not a generation of this song's length",
            file=source / "best.npy",
            key="frames",
            expected=total,
            found=previous.best.shape[0],
        )


def _same_path(a: object, b: object) -> bool:
    return isinstance(a, str) and isinstance(b, str) and Path(a).resolve() == Path(b).resolve()


def stretch_frames(request: EditRequest, fps: float, total: int) -> tuple[int, int]:
    """``(f0, f1)``: the frames ``round(from * fps) <= f < round(to * fps)``, checked."""
    f0, f1 = round(request.start_s * fps), round(request.end_s * fps)
    if not 0 <= f0 < f1 <= total:
        raise ConfigError(
            "the stretch to edit must lie inside the song and be at least one frame",
            key="--from/--to",
            expected=f"0 <= round(from * {fps:g}) < round(to * {fps:g}) <= {total}",
            found=(f0, f1),
        )
    return f0, f1


def held_channels(names: tuple[str, ...], path: bool) -> list[int]:
    """Channel indices of the MotionDim groups ``names`` (with a path: position, velocity and
    acceleration too), sorted."""
    held: set[int] = set()
    for name in (*names, *(("position", "velocity", "acceleration") if path else ())):
        if name not in MotionDim.GROUPS:
            raise ConfigError(
                "unknown channel group",
                key="--keep-channels",
                expected=sorted(MotionDim.GROUPS),
                found=name,
            )
        held.update(range(MotionDim.CHANNELS)[MotionDim.GROUPS[name]])
    return sorted(held)


def with_path(previous: np.ndarray, path_file: Path, f0: int, f1: int, fps: float) -> np.ndarray:
    """``previous`` with the stretch's position replaced by the path in ``path_file`` and the
    stretch's velocity and acceleration by its derivatives (frames outside untouched)."""
    try:
        path = np.load(path_file, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise DataError(f"cannot read the path: {exc}", file=path_file) from exc
    if path.ndim == 2 and path.shape == (previous.shape[0], 3):
        path = path[f0:f1]
    if path.shape != (f1 - f0, 3) or not np.isfinite(path).all():
        raise DataError(
            "the path must be finite (F, 3): the stretch's or the song's frames",
            file=path_file,
            expected=(f1 - f0, 3),
            found=path.shape,
        )
    target = previous.copy()
    target[f0:f1, MotionDim.POSITION] = path
    velocity = time_derivative(target[:, MotionDim.POSITION].astype(np.float64), fps)
    target[f0:f1, MotionDim.VELOCITY] = velocity[f0:f1]
    merged = target[:, MotionDim.VELOCITY].astype(np.float64)
    target[f0:f1, MotionDim.ACCELERATION] = time_derivative(merged, fps)[f0:f1]
    return target


def edit_window(f0: int, f1: int, total: int, pad: int) -> tuple[int, int]:
    """``(w0, w1)``: the stretch with ``pad`` known frames each side, grown to MIN_FRAMES."""
    w0, w1 = max(0, f0 - pad), min(total, f1 + pad)
    while w1 - w0 < MIN_FRAMES and (w0 > 0 or w1 < total):
        w0, w1 = max(0, w0 - 1), min(total, w1 + 1)
    return w0, w1


def edit_song(
    sampler: SpeculativeSampler,
    analysis: SongAnalysis,
    sampling: SamplingConfig,
    previous: np.ndarray,
    request: EditRequest,
) -> EditResult:
    """Regenerate the requested stretch of ``previous (F, 25)`` (the earlier result of this
    song); every frame outside it is returned unchanged."""
    fps = sampler.fps
    total = song_frames(analysis, fps)
    if previous.shape != (total, MotionDim.CHANNELS):
        raise DataError(
            "the earlier result is not a generation of this song at this model's fps",
            file=request.source,
            expected=(total, MotionDim.CHANNELS),
            found=previous.shape,
        )
    f0, f1 = stretch_frames(request, fps, total)
    held = held_channels(request.keep_channels, request.path is not None)
    target = previous if request.path is None else with_path(previous, request.path, f0, f1, fps)
    w0, w1 = edit_window(f0, f1, total, max(sampling.overlap_frames, 1))
    condition = song_condition(analysis, (w0 / fps, w1 / fps))
    context = song_context(
        sampler, _before(analysis, target, f0, fps), _index(analysis, f0, fps), f0 / fps, analysis
    )
    if context is not None:
        condition = replace(condition, context=context[1])
    # a floor-frame model draws in the window's floor frame; a world model where it is
    floor = sampler.phrase_frame == "floor"
    frame = frame_at(target[w0:w1], 0) if floor else FloorFrame((0.0, 0.0), 0.0)
    window = to_floor(target[w0:w1], frame) if floor else target[w0:w1]
    inpaint = edit_inpaint(sampler, window, f0 - w0, f1 - w0, held, tempo=condition.tempo)
    drawn = sampler.generate(condition, w1 - w0, sampling, inpaint)
    song, chosen = _splice_best(sampler, drawn, target, (f0, f1, w0), held, analysis, frame)
    record = EditRecord(
        source=str(request.source),
        from_s=request.start_s,
        to_s=request.end_s,
        frames=(f0, f1),
        window=(w0, w1),
        keep_channels=request.keep_channels,
        held_channels=tuple(held),
        path=None if request.path is None else str(request.path),
        selected_candidate=chosen.index,
        seams=tuple(SeamJump(**jump) for jump in seam_jumps(song.motion, [f0, f1])),
    )
    result = GenerationResult(
        best=song,
        candidates=(song,),
        metrics=replace(drawn.metrics, selected_passed=song.sanity.passed),
        fps=fps,
        verdict=_verdict(song, drawn, f0, f1, total, held),
        refinement=drawn.refinement if chosen is drawn.best else None,
    )
    return EditResult(result, song_condition(analysis, (0.0, analysis.duration)), record)


def _before(analysis: SongAnalysis, motion: np.ndarray, f0: int, fps: float) -> list[np.ndarray]:
    """The song's phrases that end at or before frame ``f0``: the edit's history."""
    bounds = [(round(s * fps), round(e * fps)) for s, e, _ in song_spans(analysis, fps)]
    return [motion[a:b] for a, b in bounds if b <= f0 and b > a]


def _index(analysis: SongAnalysis, f0: int, fps: float) -> int:
    return sum(round(e * fps) <= f0 for _, e, _ in song_spans(analysis, fps))


def _splice_best(
    sampler: SpeculativeSampler,
    drawn: GenerationResult,
    target: np.ndarray,
    frames: tuple[int, int, int],
    held: list[int],
    analysis: SongAnalysis,
    frame: FloorFrame,
) -> tuple[Candidate, Candidate]:
    """Each candidate (rank order, the selected one first), drawn in ``frame``, spliced into the
    song; the first
    whose song passes, else the top one: (the song as a candidate, the window's candidate)."""
    f0, f1, w0 = frames
    order = [drawn.best, *(c for c in drawn.candidates if c.index != drawn.best.index)]
    songs = np.stack([target] * len(order))
    for k, candidate in enumerate(order):
        placed = candidate.motion if frame.is_identity else from_floor(candidate.motion, frame)
        drawn_motion = coherent(placed, 0, len(placed), sampler.fps, [])
        songs[k, f0:f1] = crossfade(target[f0:f1], drawn_motion[f0 - w0 : f1 - w0])
        songs[k][f0:f1, held] = target[f0:f1, held]
        # the fade's own slope enters D[position]: derive velocity/acceleration after it
        songs[k] = coherent(songs[k], f0, f1, sampler.fps, held)
    condition = song_condition(analysis, (0.0, analysis.duration))
    reports = sampler.assessor.check(songs, condition)
    k = next((i for i, r in enumerate(reports) if r.passed), 0)
    chosen = order[k]
    song = sampler.assessor.candidates(
        songs[k : k + 1], [chosen.seed], condition, [reports[k]], [chosen.index]
    )[0]
    return song, chosen


def coherent(motion: np.ndarray, f0: int, f1: int, fps: float, held: list[int]) -> np.ndarray:
    """``motion`` with velocity and acceleration inside ``f0:f1`` (unless held) the latent
    contract's derivatives of its position and velocity; frames outside untouched."""
    out = motion.copy()
    for source, target in (("position", "velocity"), ("velocity", "acceleration")):
        channels = range(MotionDim.CHANNELS)[MotionDim.GROUPS[target]]
        if any(c in held for c in channels):
            continue
        derivative = time_derivative(out[:, MotionDim.GROUPS[source]].astype(np.float64), fps)
        out[f0:f1, MotionDim.GROUPS[target]] = derivative[f0:f1]
    return out


def crossfade(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """``new (L, 25)`` faded in from ``old`` over its first and last ``RAMP_FRAMES`` frames
    (smootherstep weights, 0 on the ``HELD_EDGE`` frames at each end; phase on the circle,
    quaternions renormalised)."""
    frames = old.shape[0]
    ramp = min(RAMP_FRAMES, frames // 4)
    if ramp == 0:
        return new
    # Weight 0 on the two frames at each end: the kept neighbours' stated velocity and
    # acceleration (central differences reaching one and two frames in) stay coherent.
    k = np.arange(frames)
    u = (np.minimum(k, frames - 1 - k) - (HELD_EDGE - 1)) / (ramp + 1)
    w = np.clip(u, 0.0, 1.0)
    # smootherstep: its first and second derivatives vanish at both ends, so the derived
    # velocity and acceleration do not jump where the fade starts
    w = (w * w * w * (w * (6 * w - 15) + 10))[:, None]  # 0 at the seams, 1 inside
    new = new.copy()
    q = MotionDim.QUATERNION
    flip = np.sum(new[:, q] * old[:, q], axis=1) < 0  # q and -q: blend the nearer one
    new[flip, q] *= -1
    out = old + w * (new - old)
    step = (new[:, MotionDim.PHASE] - old[:, MotionDim.PHASE] + 0.5) % 1.0 - 0.5
    out[:, MotionDim.PHASE] = (old[:, MotionDim.PHASE] + w[:, 0] * step) % 1.0
    quat = out[:, MotionDim.QUATERNION]
    out[:, MotionDim.QUATERNION] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return out.astype(np.float32)


def seam_jumps(motion: np.ndarray, seams: list[int]) -> list[dict[str, float]]:
    """Per seam frame ``s`` (``0 < s < F``): the jump of velocity and acceleration between frames
    ``s - 1`` and ``s`` (norm), and each as a ratio to the song's median frame-to-frame change
    of the same group (1 = an ordinary frame; large = a visible seam)."""
    out: list[dict[str, float]] = []
    for group in ("velocity", "acceleration"):
        x = motion[:, MotionDim.GROUPS[group]].astype(np.float64)
        steps = np.linalg.norm(np.diff(x, axis=0), axis=1)  # (F - 1,)
        typical = float(np.median(steps)) or 1e-12
        for i, s in enumerate(s for s in seams if 0 < s < motion.shape[0]):
            if len(out) <= i:
                out.append({"frame": float(s)})
            out[i][group] = float(steps[s - 1])
            out[i][f"{group}_ratio"] = float(steps[s - 1] / typical)
    return out


def _verdict(
    song: Candidate, drawn: GenerationResult, f0: int, f1: int, total: int, held: list[int]
) -> Verdict:
    m = drawn.metrics
    passed = song.sanity.passed
    message = (
        f"frames {f0}..{f1 - 1} of {total} regenerated"
        + (f" with {len(held)} channels held" if held else "")
        + f"; every other frame kept; {m.raw_passed} of {m.num_samples} candidates passed "
        + "before refinement; the edited song "
        + ("passes" if passed else "fails")
        + " the sanity checks"
    )
    return Verdict("ok" if passed else "song_failed_sanity", message)
