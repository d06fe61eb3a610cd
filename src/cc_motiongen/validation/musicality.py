"""Heuristic musicality scorer, vectorised over candidates (docs/selection.md).

:class:`MusicalityScorer` scores every candidate of an ``(N, F, 25)`` batch against one
:class:`~cc_motiongen.types.AudioCondition`. The audio side (features at the motion's frame
times, onsets, beats, bars, confidence) is computed once per batch; the motion side is NumPy over
the whole batch. Times are seconds on both sides: motion frame ``i`` is at ``i / fps``, audio
frame ``j`` at ``j / condition.fps``, beats and bars as given. Every component lies in [0, 1]:

* ``beat_alignment``: motion accents (prominent dips of the momentum channel, the body's
  kinetic energy: where its speed dips, as a viewer and the kinematic beats of the Beat Alignment
  Score see the beat; ``beats.momentum_accents``) against the beat times, an F-measure of
  Gaussian matches: precision (each accent to its nearest beat) and recall (each beat to its
  nearest accent), sigma = ``beat_tolerance`` x beat period;
* ``onset_alignment``: the same F-measure of the motion accents against the peaks of the audio
  onset strength;
* ``energy_match``: the best Pearson correlation of audio RMS with speed (|velocity channel|)
  over lags up to ``max_lag_s`` (motion after audio is a positive lag), negatives cut to 0; the
  lag is reported as ``energy_lag_s``. Both curves are first averaged over one beat: dancers
  slow down on the beat where the audio is loudest, so the envelopes are what should agree;
* ``phrase_landing``: (the motion's end is near a bar line: Gaussian of the distance, sigma =
  ``landing_tolerance`` x beat period) x (it slows down over its last beat: 1 - mean speed in
  the last beat / mean speed before it, clipped to [0, 1]);
* ``momentum_continuity``: ``1 - ‖Δ²m‖ / (2 ‖Δm‖)`` of the momentum channel: 1 for a constant or
  slowly varying momentum, near 0 for a spike train or a frame-to-frame zig-zag (the ratio is at
  most 2 by the triangle inequality);
* ``tension_arc``: the best lagged correlation of tension with the spectral centroid (both
  averaged over one beat), negatives cut to 0; the lag is reported as ``tension_lag_s``.

``confidence`` multiplies ``missing_beats_confidence`` when fewer than two beats fall in the clip,
``missing_bars_confidence`` when no bar line does, and a ramp from 0 to 1 as the audio's
variation goes from ``flat_audio_std`` to twice that. The variation is the larger relative spread
``(P90 - P10) / (P90 + P10)`` of RMS and spectral centroid over the clip: about 0 for a steady
tone, 0.03 for white noise, at least 0.28 for any 8 s window of the real music in
``shared/data`` (percentiles, so the STFT's padded edge frames do not count).

``total = confidence x sum(w_i c_i) / sum(w_i)``. A non-finite candidate scores 0
everywhere with confidence 0, so NaN never leaves the scorer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import uniform_filter1d

from cc_motiongen.config import MusicalityConfig
from cc_motiongen.errors import ConfigError, DataError
from cc_motiongen.types import AudioCondition, AudioFeatures, MotionDim, MotionTrajectory
from cc_motiongen.types import MusicalityScore as Score
from cc_motiongen.validation.beats import (
    check_fps,
    check_motion_batch,
    check_times,
    event_distances,
    gaussian_match,
    local_maxima,
    masked_mean,
    momentum_accents,
    nearest_distance,
)

COMPONENTS: tuple[str, ...] = (
    "beat_alignment",
    "onset_alignment",
    "energy_match",
    "phrase_landing",
    "momentum_continuity",
    "tension_arc",
)
BEATS_PER_BAR = 4  # the on-disk format: bars are every fourth beat
DEFAULT_BEAT_PERIOD_S = 0.5  # 120 bpm, only when neither tempo nor two beats are known
BEAT_PERIOD_RANGE_S = (0.1, 10.0)
MIN_OVERLAP_FRAMES = 8  # a lagged correlation needs at least this many overlapping frames
FLAT_REL = 1e-7  # a series whose std is below this fraction of its magnitude is constant
TINY = 1e-12
SPREAD_LOW, SPREAD_HIGH = 10.0, 90.0  # percentiles of the audio variation measure


@dataclass(frozen=True)
class MusicContext:
    """The audio side of a batch, at the motion's frame times (computed once per batch)."""

    frames: int
    fps: float
    rms: np.ndarray  # (F,)
    centroid: np.ndarray  # (F,)
    onsets: np.ndarray  # (K,) seconds, peaks of onset strength
    beats: np.ndarray  # beats inside the clip, seconds
    bar_lines: np.ndarray  # bar lines up to past the clip end, seconds
    period: float  # beat period, seconds
    confidence: float


# ---------------------------------------------------------------- the audio side


def beat_period(condition: AudioCondition, beats: np.ndarray) -> float:
    """Seconds per beat: from tempo, else the median beat spacing, else 120 bpm.

    Clipped to [0.1 s, 10 s] (600 to 6 bpm): outside that, the scorer's windows mean nothing.
    """
    if condition.tempo is not None and np.isfinite(condition.tempo) and condition.tempo > 0:
        period = 60.0 / float(condition.tempo)
    else:
        spacing = float(np.median(np.diff(beats))) if beats.size >= 2 else 0.0
        period = spacing if spacing > 0 else DEFAULT_BEAT_PERIOD_S
    return float(np.clip(period, *BEAT_PERIOD_RANGE_S))


def bar_lines(bars: np.ndarray, period: float, end: float) -> np.ndarray:
    """Bar lines, plus the extrapolated ones either side of ``end`` (a phrase ends on a bar)."""
    if bars.size == 0:
        return bars
    spacing = float(np.median(np.diff(bars))) if bars.size >= 2 else 0.0
    bar = spacing if spacing > 0 else BEATS_PER_BAR * period
    whole = np.floor(max(end - bars[-1], 0.0) / bar)  # the two bar lines either side of end
    return np.unique(np.concatenate([bars, bars[-1] + bar * np.array([whole, whole + 1.0])]))


def relative_spread(x: np.ndarray) -> float:
    """``(P90 - P10) / (P90 + P10)`` of a non-negative series: 0 when constant, robust to edges."""
    lo, hi = np.percentile(x, [SPREAD_LOW, SPREAD_HIGH])
    return float((hi - lo) / (abs(hi) + abs(lo) + TINY))


def audio_variation(rms: np.ndarray, centroid: np.ndarray) -> float:
    """How much the audio changes: the larger relative spread of RMS and spectral centroid.

    A steady tone measures ~0, white noise ~0.03, 8 s of real music 0.28 or more.
    """
    return max(relative_spread(rms), relative_spread(centroid))


def accent_half_window(window: float, period: float, fps: float) -> int:
    """Half-width in frames of the accent peak window: a fraction of the beat period."""
    return max(round(window * period * fps), 1)


def onset_times(
    onset: np.ndarray, fps: float, period: float, config: MusicalityConfig
) -> np.ndarray:
    """Peaks of the onset-strength curve in seconds (same accent rule as the motion)."""
    half = accent_half_window(config.accent_window, period, fps)
    return np.flatnonzero(local_maxima(onset[None], half, config.accent_prominence)[0]) / fps


def music_context(
    condition: AudioCondition, frames: int, fps: float, config: MusicalityConfig
) -> MusicContext:
    """Everything the scorer needs from the audio, resampled to the motion's frame times."""
    features = np.asarray(condition.features, dtype=np.float64)
    if features.ndim != 2 or features.shape[1] <= AudioFeatures.ONSET or features.shape[0] < 2:
        raise DataError("audio features must be (T >= 2, 163)", found=features.shape)
    if not np.isfinite(features).all():
        raise DataError("audio features have non-finite values", key="features")
    audio_fps = check_fps(condition.fps)
    audio_t = np.arange(features.shape[0]) / audio_fps
    motion_t = np.arange(frames) / fps
    end = frames / fps
    all_beats = check_times(condition.beat_times, "beat_times")
    beats = all_beats[(all_beats >= 0) & (all_beats <= end)]
    bars = check_times(condition.bar_times, "bar_times")
    period = beat_period(condition, all_beats)
    lines = bar_lines(bars, period, end)
    onset = features[:, AudioFeatures.ONSET]
    rms = np.interp(motion_t, audio_t, features[:, AudioFeatures.RMS])
    centroid = np.interp(motion_t, audio_t, features[:, AudioFeatures.CENTROID])
    bars_in_clip = lines[(lines >= 0) & (lines <= end)]
    return MusicContext(
        frames=frames,
        fps=fps,
        rms=rms,
        centroid=centroid,
        onsets=onset_times(onset, audio_fps, period, config),
        beats=beats,
        bar_lines=lines,
        period=period,
        confidence=confidence(config, beats, bars_in_clip, audio_variation(rms, centroid)),
    )


def confidence(
    config: MusicalityConfig, beats: np.ndarray, bars: np.ndarray, variation: float
) -> float:
    """Evidence factor in [0, 1]: shrinks without beats, without bars, for near-constant audio."""
    value = 1.0
    if beats.size < 2:
        value *= config.missing_beats_confidence
    if bars.size == 0:
        value *= config.missing_bars_confidence
    ramp = (variation - config.flat_audio_std) / config.flat_audio_std  # 0 at flat, 1 at twice
    return value * float(np.clip(ramp, 0.0, 1.0))


# ---------------------------------------------------------------- components, batch -> (N,)


def match_f_measure(
    mask: np.ndarray, fps: float, events: np.ndarray, sigma: float, margin: int
) -> np.ndarray:
    """F-measure of Gaussian matches between accent frames ``(N, F)`` and event times.

    Recall counts only events at least ``margin`` frames inside the clip: an accent cannot be
    detected at the clip's edges, so an event there is no evidence against the motion.
    """
    frames = mask.shape[1]
    inner = events[(events >= margin / fps) & (events <= (frames - 1 - margin) / fps)]
    if events.size == 0 or inner.size == 0:
        return np.zeros(mask.shape[0])
    frame_t = np.arange(frames) / fps
    to_event = gaussian_match(nearest_distance(frame_t, events), sigma)  # (F,)
    precision = masked_mean(np.broadcast_to(to_event, mask.shape), mask)
    recall = gaussian_match(event_distances(mask, fps, inner), sigma).mean(axis=1)
    denom = precision + recall
    return np.where(denom > 0, 2.0 * precision * recall / np.maximum(denom, TINY), 0.0)


def envelope(x: np.ndarray, frames: int) -> np.ndarray:
    """Moving average over ``frames`` along time: removes the beat-rate ripple of a curve.

    Dancers slow down on the beat while the audio is loudest there, so the raw curves are in
    anti-phase at the beat rate; energy and tension are about the envelope, beat to beat.
    """
    return uniform_filter1d(x, size=frames, axis=-1, mode="nearest")


def window_sums(x: np.ndarray, window: int) -> np.ndarray:
    """``(N, F - window + 1)`` sums of every run of ``window`` frames (running sums)."""
    c = np.concatenate([np.zeros((x.shape[0], 1)), np.cumsum(x, axis=1)], axis=1)
    return c[:, window:] - c[:, :-window]


def lagged_pearson(motion: np.ndarray, audio: np.ndarray, max_lag: int) -> np.ndarray:
    """``(N, 2 max_lag + 1)`` correlations of ``motion[:, L + k : L + k + W]`` with
    ``audio[L : L + W]`` (``L = max_lag``, ``W = F - 2L``) for every lag ``k``; 0 where either
    side is flat. Window sums come from running sums, the cross terms from one product of
    sliding windows, so all lags cost about two passes over the batch."""
    window = motion.shape[1] - 2 * max_lag
    a = motion - motion.mean(axis=1, keepdims=True)  # row-centred: well-conditioned sums
    b = audio[max_lag : max_lag + window]
    bc = b - b.mean()
    nb = float(np.sqrt(np.sum(bc * bc)))
    cross = (sliding_window_view(a, window, axis=1) * bc).sum(axis=-1)  # = sum (a - mean_a) bc
    s1, s2 = window_sums(a, window), window_sums(a * a, window)
    na = np.sqrt(np.maximum(s2 - s1 * s1 / window, 0.0))
    flat_a = na <= FLAT_REL * np.sqrt(np.sum(motion * motion, axis=1, keepdims=True)) + TINY
    flat_b = nb <= FLAT_REL * float(np.sqrt(np.sum(b * b))) + TINY
    r = cross / np.maximum(na * nb, TINY)
    r = np.nan_to_num(r, nan=0.0, posinf=0.0, neginf=0.0)
    return np.where(flat_a | flat_b, 0.0, np.clip(r, -1.0, 1.0))


def best_lagged_correlation(
    motion: np.ndarray, audio: np.ndarray, fps: float, max_lag_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Best correlation of ``motion (N, F)`` with ``audio (F,)`` over lags; (value, lag_s).

    A positive lag means the motion follows the audio: ``motion[t + lag]`` against ``audio[t]``.
    Every lag is measured over the same audio frames ``[L, F - L)`` (L the largest lag), so all
    correlations have the same sample size.
    """
    frames = motion.shape[1]
    max_lag = max(min(round(max_lag_s * fps), (frames - MIN_OVERLAP_FRAMES) // 2), 0)
    lags = np.arange(-max_lag, max_lag + 1)
    rs = lagged_pearson(motion, audio, max_lag)  # (N, lags)
    # Among equal correlations prefer the smallest |lag|: order lags by |lag| before argmax.
    order = np.argsort(np.abs(lags), kind="stable")
    best = order[np.argmax(rs[:, order], axis=1)]
    return np.clip(rs[np.arange(motion.shape[0]), best], 0.0, 1.0), lags[best] / fps


def phrase_landing(speed: np.ndarray, music: MusicContext, config: MusicalityConfig) -> np.ndarray:
    """Ends near a bar line (Gaussian) times slows down over its last beat (ratio of speeds)."""
    end = music.frames / music.fps
    lines = music.bar_lines if music.bar_lines.size else music.beats
    d = nearest_distance(np.array([end]), lines)[0] if lines.size else np.inf
    near_bar = float(gaussian_match(np.array(d), config.landing_tolerance * music.period))
    last_beat = np.arange(music.frames) / music.fps >= end - music.period
    if last_beat.all() or not last_beat.any():
        return np.zeros(speed.shape[0])
    final = masked_mean(speed, np.broadcast_to(last_beat, speed.shape))
    before = masked_mean(speed, np.broadcast_to(~last_beat, speed.shape))
    slowing = np.clip(1.0 - final / np.maximum(before, TINY), 0.0, 1.0)
    return near_bar * np.where(before > TINY, slowing, 1.0)


def momentum_continuity(momentum: np.ndarray) -> np.ndarray:
    """``1 - ‖Δ²m‖ / (2 ‖Δm‖)``: 1 when smooth or constant, towards 0 for spikes and zig-zags."""
    first, second = np.diff(momentum, axis=1), np.diff(momentum, n=2, axis=1)
    d1, d2 = np.sqrt(np.sum(first * first, axis=1)), np.sqrt(np.sum(second * second, axis=1))
    ratio = np.where(d1 > TINY, d2 / np.maximum(2.0 * d1, TINY), 0.0)
    return np.clip(1.0 - ratio, 0.0, 1.0)


# ---------------------------------------------------------------- the scorer


class MusicalityScorer:
    """Ranks candidates by how musical they are, with every component returned."""

    def __init__(self, config: MusicalityConfig) -> None:
        self.config = config
        weights = np.array([getattr(config, f"w_{name}") for name in COMPONENTS])
        if weights.sum() <= 0:
            raise ConfigError(
                "musicality weights must not all be zero",
                key="musicality.w_*",
                expected="sum > 0",
                found=dict(zip(COMPONENTS, weights.tolist(), strict=True)),
            )
        self.weights = weights / weights.sum()

    def score(self, traj: MotionTrajectory, condition: AudioCondition) -> Score:
        """One trajectory: exactly ``score_batch(traj.data[None], traj.fps, condition)[0]``."""
        return self.score_batch(traj.data[None], traj.fps, condition)[0]

    def score_batch(self, motion: np.ndarray, fps: float, condition: AudioCondition) -> list[Score]:
        """Score ``(N, F, 25)`` candidates against one condition; one record per candidate."""
        batch = check_motion_batch(motion, MIN_OVERLAP_FRAMES)
        fps = check_fps(fps)
        music = music_context(condition, batch.shape[1], fps, self.config)
        finite = np.isfinite(batch).all(axis=(1, 2))
        clean = batch if finite.all() else np.where(finite[:, None, None], batch, 0.0)
        with np.errstate(over="ignore", invalid="ignore"):
            comps, energy_lag, tension_lag = self.components(clean, music)
        comps = np.where(finite[:, None] & np.isfinite(comps), np.clip(comps, 0.0, 1.0), 0.0)
        conf = np.where(finite, music.confidence, 0.0)
        total = conf * (comps * self.weights).sum(axis=1)  # no matmul: same sums for any N
        rows = zip(
            total.tolist(),
            conf.tolist(),
            comps.tolist(),
            energy_lag.tolist(),
            tension_lag.tolist(),
            strict=True,
        )
        return [  # building records only, from plain Python numbers
            Score(t, c, dict(zip(COMPONENTS, parts, strict=True)), e, g)
            for t, c, parts, e, g in rows
        ]

    def components(
        self, motion: np.ndarray, music: MusicContext
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(N, 6)`` components in ``COMPONENTS`` order, and the energy and tension lags."""
        c = self.config
        fps = music.fps
        # Channel-major copies of the few channels used: one strided pass, then contiguous rows.
        velocity = np.moveaxis(motion[..., MotionDim.VELOCITY], -1, 0).copy()  # (3, N, F)
        speed = np.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
        momentum = np.ascontiguousarray(motion[..., MotionDim.MOMENTUM])
        tension_curve = np.ascontiguousarray(motion[..., MotionDim.TENSION])
        half = accent_half_window(c.accent_window, music.period, fps)
        accents = momentum_accents(momentum, half, c.accent_prominence)
        sigma = c.beat_tolerance * music.period
        beat = max(round(music.period * fps), 1)  # envelopes: one-beat moving averages
        energy, energy_lag = best_lagged_correlation(
            envelope(speed, beat), envelope(music.rms, beat), fps, c.max_lag_s
        )
        tension, tension_lag = best_lagged_correlation(
            envelope(tension_curve, beat),
            envelope(music.centroid, beat),
            fps,
            c.max_lag_s,
        )
        comps = np.stack(
            [
                match_f_measure(accents, fps, music.beats, sigma, half),
                match_f_measure(accents, fps, music.onsets, sigma, half),
                energy,
                phrase_landing(speed, music, c),
                momentum_continuity(momentum),
                tension,
            ],
            axis=1,
        )
        return comps, energy_lag, tension_lag
