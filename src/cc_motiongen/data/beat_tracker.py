"""Dynamic-programming beat tracking at a known tempo (Ellis, Beat Tracking by Dynamic
Programming, 2007), in NumPy: the same beats as ``librosa.beat.beat_track(onset_envelope=...,
bpm=..., tightness=..., trim=False)`` without its numba kernels.

With ``P`` frames per beat (``round(fps * 60 / bpm)``):

1. the local score is the onset envelope (divided by its standard deviation) smoothed by a
   Gaussian of ``P / 32`` frames;
2. ``C[i] = L[i] + max_d (C[i - d] - tightness * log(d / P)^2)`` over ``d`` in
   ``[round(P / 2), 2 P]``, with a back-link to the best ``i - d`` (none before the first frame
   whose local score reaches 1 % of the maximum). Every ``d`` is at least ``round(P / 2)``, so
   a block of that many frames depends only on frames before it: the recursion runs a block at
   a time, vectorised within the block;
3. the last beat is the last local maximum of ``C`` at least half the median of its local
   maxima; the beats are the back-links from it. Frames at either end without onset energy in
   their smoothed score are dropped.
"""

from __future__ import annotations

import numpy as np

START_FRACTION = 0.01  # the first beat's local score is at least this x the maximum
WINDOW_WIDTHS = 32.0  # the Gaussian's standard deviation is P / this


def local_score(onset: np.ndarray, period: float) -> np.ndarray:
    """The normalised onset envelope convolved with the Gaussian of ``period / 32`` frames."""
    norm = onset / (onset.std(ddof=1) + np.finfo(onset.dtype).tiny)
    window = np.exp(-0.5 * (np.arange(-period, period + 1) * WINDOW_WIDTHS / period) ** 2)
    return np.convolve(norm, window, mode="same")


def cumulative_score(
    score: np.ndarray, period: float, tightness: float
) -> tuple[np.ndarray, np.ndarray]:
    """``C`` and the back-links of step 2 (``-1``: no earlier beat)."""
    n = score.size
    near, far = int(np.round(period / 2)), int(2 * period)
    gaps = np.arange(near, far + 1)  # d, ascending: ties go to the nearest, as librosa's loop
    penalty = tightness * (np.log(gaps) - np.log(period)) ** 2
    cumulative = np.empty(n)
    backlink = np.full(n, -1, dtype=np.int64)
    started = np.maximum.accumulate(score >= START_FRACTION * score.max())
    step = max(near, 1)
    for first in range(0, n, step):
        rows = np.arange(first, min(first + step, n))
        previous = rows[:, None] - gaps[None, :]  # (B, D)
        valid = previous >= 0
        candidates = np.where(valid, cumulative[np.maximum(previous, 0)] - penalty, -np.inf)
        best = np.argmax(candidates, axis=1)
        found = valid[np.arange(rows.size), best]
        best_score = candidates[np.arange(rows.size), best]
        cumulative[rows] = score[rows] + np.where(found, best_score, 0.0)
        backlink[rows] = np.where(found & started[rows], previous[np.arange(rows.size), best], -1)
    return cumulative, backlink


def last_beat(cumulative: np.ndarray) -> int:
    """The last local maximum of ``C`` at least half the median of its local maxima."""
    padded = np.pad(cumulative, 1, mode="edge")
    peaks = (cumulative > padded[:-2]) & (cumulative >= padded[2:])
    if not peaks.any():
        return cumulative.size - 1
    threshold = 0.5 * np.median(cumulative[peaks])
    chosen = np.flatnonzero(peaks & (cumulative >= threshold))
    return int(chosen[-1]) if chosen.size else cumulative.size - 1


def track(onset: np.ndarray, fps: float, bpm: float, tightness: float) -> np.ndarray:
    """Beat frames (ascending) of the onset envelope ``onset`` at ``fps`` frames per second."""
    onset = np.asarray(onset, dtype=np.float64)
    if bpm <= 0 or tightness <= 0:
        raise ValueError(f"bpm and tightness must be > 0, found {bpm} and {tightness}")
    if not onset.any():
        return np.zeros(0, dtype=np.int64)
    period = float(np.round(fps * 60.0 / bpm))
    score = local_score(onset, period)
    cumulative, backlink = cumulative_score(score, period, tightness)
    beats = []
    frame = last_beat(cumulative)
    while frame >= 0:
        beats.append(frame)
        frame = int(backlink[frame])
    frames = np.asarray(beats[::-1], dtype=np.int64)
    energetic = np.flatnonzero(score > 0.0)  # the tracker pads no beat onto silent ends
    return frames[(frames >= energetic[0]) & (frames <= energetic[-1])]
