"""Beat and accent utilities, and the literature's Beat Alignment Score
(Li et al. 2021, AI Choreographer).

Everything here works on whole batches ``(N, F)`` with NumPy comparisons along the time axis:
peaks and minima are boolean masks, and the distance from a time to the nearest event of every
candidate comes from forward/backward running maxima of event indices, never from a Python loop
over candidates or frames.

The Beat Alignment Score (BAS) is ``mean(exp(-d**2 / (2 * sigma**2)))`` over a list of beats,
``d`` being the distance in seconds to the nearest beat of the other list. Two directions are in
use in the literature and both are reported:

* ``music_to_motion``: for every music beat, the nearest motion beat (Bailando, Lodge);
* ``motion_to_music``: for every motion (kinematic) beat, the nearest music beat (AIST++/FACT).

Kinematic beats are the local minima of the Gaussian-smoothed speed, as in AIST++ and Bailando
(their smoothing is 5 frames at 60 fps; here it is stated in seconds so any fps gives the same
curve). Published numbers use sigma = 3 frames (0.05 s at 60 fps, 0.1 s at 30 fps): always
state sigma and fps beside a BAS.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d, minimum_filter1d

from cc_motiongen.contract import time_derivative
from cc_motiongen.data.motion_beats import KINEMATIC_SMOOTH_S, check_fps, local_minima
from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import AudioCondition, BeatAlignment, MotionDim

Direction = Literal["music_to_motion", "motion_to_music"]
DIRECTIONS: tuple[str, ...] = get_args(Direction)


# ---------------------------------------------------------------- validation of arguments


def check_motion_batch(
    motion: np.ndarray, min_frames: int = 2, dtype: type | None = np.float64
) -> np.ndarray:
    """``(N, F, 25)`` float array with at least ``min_frames`` frames, as ``dtype`` (None: kept)."""
    motion = np.asarray(motion)
    if motion.ndim != 3 or motion.shape[2] != MotionDim.CHANNELS or motion.shape[1] < min_frames:
        raise ShapeError(
            "motion batch must be (N, F, 25)",
            expected=f"(N, F >= {min_frames}, {MotionDim.CHANNELS})",
            found=motion.shape,
        )
    if not np.issubdtype(motion.dtype, np.floating):
        raise ShapeError("motion must be a float array", expected="float", found=motion.dtype)
    return motion if dtype is None else motion.astype(dtype, copy=False)


def check_times(times: np.ndarray, key: str) -> np.ndarray:
    """1-D finite float64 times in seconds, sorted."""
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1:
        raise ShapeError("times must be 1-D seconds", key=key, expected="(K,)", found=times.shape)
    if not np.isfinite(times).all():
        raise DataError("times must be finite", key=key)
    return np.sort(times)


# ---------------------------------------------------------------- events and distances


def local_maxima(x: np.ndarray, half_window: int, prominence: float) -> np.ndarray:
    """Accents of ``(N, F)``: window maxima that rise ``prominence`` x std above the window's min.

    A frame is an accent when it is the largest of the ``2 * half_window + 1`` frames around it
    and stands above the smallest of them by ``prominence`` times the clip's standard deviation
    (so ripples and flat stretches are not accents). The first frame of a plateau counts once;
    the two end frames never count, since a rise cut off by the clip is not a peak.
    """
    size = 2 * max(int(half_window), 1) + 1
    low = minimum_filter1d(x, size=size, axis=-1, mode="nearest")
    peak = x >= maximum_filter1d(x, size=size, axis=-1, mode="nearest")
    peak &= x - low > prominence * x.std(axis=-1, keepdims=True)
    peak[..., 1:] &= x[..., 1:] > x[..., :-1]
    peak[..., 0] = False
    peak[..., -1] = False
    return peak


def momentum_accents(momentum: np.ndarray, half_window: int, prominence: float) -> np.ndarray:
    """``(N, F)`` accents of the momentum channel: its prominent dips (window minima that lie
    ``prominence`` x std below the window's maximum, as :func:`local_maxima` of ``-momentum``).

    Momentum is the body's kinetic energy per kilogram (the capture encoder's mean over joints of
    ``|v|^2 / 2``), so its dips are where the body's speed dips: the kinematic beats, where a
    viewer sees the beat (a hit, a stop, a change of direction; Kim et al., 2003; AIST++).
    """
    return local_maxima(-np.asarray(momentum), half_window, prominence)


def nearest_distance(query: np.ndarray, events: np.ndarray) -> np.ndarray:
    """Distance from every query time to the nearest event (both 1-D seconds); inf if none."""
    if events.size == 0:
        return np.full(query.shape, np.inf)
    events = np.sort(events)
    right = np.clip(np.searchsorted(events, query), 0, events.size - 1)
    left = np.clip(right - 1, 0, events.size - 1)
    return np.minimum(np.abs(query - events[left]), np.abs(events[right] - query))


def event_distances(mask: np.ndarray, fps: float, query: np.ndarray) -> np.ndarray:
    """``(N, K)`` distance from each query time to the nearest event frame of each candidate.

    ``mask`` is ``(N, F)``; events sit at ``frame / fps``. A candidate without events gets inf.
    The previous and next event index of every frame come from running max/min accumulations.
    """
    n, frames = mask.shape
    idx = np.arange(frames)
    prev = np.maximum.accumulate(np.where(mask, idx, -1), axis=1)  # last event <= frame
    nxt = np.minimum.accumulate(np.where(mask, idx, frames)[:, ::-1], axis=1)[:, ::-1]
    k = np.clip(np.floor(query * fps).astype(np.int64), 0, frames - 1)  # frame at/before query
    k_next = np.clip(k + 1, 0, frames - 1)
    p, q = prev[:, k], nxt[:, k_next]  # (N, K)
    d_prev = np.where(p >= 0, np.abs(query - p / fps), np.inf)
    d_next = np.where(q < frames, np.abs(q / fps - query), np.inf)
    # C order: fancy indexing may hand back a transposed layout, whose row sums would then be
    # accumulated in a different order for N = 1 and N > 1.
    return np.ascontiguousarray(np.minimum(d_prev, d_next).reshape(n, query.size))


def gaussian_match(d: np.ndarray, sigma: float) -> np.ndarray:
    """``exp(-d**2 / (2 sigma**2))``, 0 where ``d`` is inf."""
    with np.errstate(all="ignore"):  # inf distances and degenerate sigma end as 0 below
        g = np.exp(-np.square(d) / (2.0 * sigma * sigma))
    return np.nan_to_num(g, nan=0.0)


def masked_mean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean of ``values`` over ``mask`` along the last axis; 0 where the mask is empty."""
    count = mask.sum(axis=-1)
    total = np.where(mask, values, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), 0.0)


# ---------------------------------------------------------------- Beat Alignment Score


def beat_alignment_score(
    motion_beats: np.ndarray, music_beats: np.ndarray, sigma: float, direction: Direction
) -> float:
    """The literature's BAS of two beat lists (seconds): mean Gaussian of nearest distances.

    ``music_to_motion`` averages over music beats (Bailando, Lodge); ``motion_to_music`` over
    motion beats (AIST++/FACT). An empty list to average over, or to match against, gives 0.
    """
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {DIRECTIONS}, found {direction!r}")
    if not np.isfinite(sigma) or sigma <= 0:
        raise ValueError(f"sigma must be a positive number of seconds, found {sigma!r}")
    motion = check_times(motion_beats, "motion_beats")
    music = check_times(music_beats, "music_beats")
    source, target = (music, motion) if direction == "music_to_motion" else (motion, music)
    if source.size == 0:
        return 0.0
    return float(gaussian_match(nearest_distance(source, target), sigma).mean())


def speed_batch(motion: np.ndarray, fps: float) -> np.ndarray:
    """``(N, F)`` speed of the position channels by the latent contract's derivative."""
    return np.linalg.norm(time_derivative(motion[..., MotionDim.POSITION], fps), axis=-1)


def kinematic_beat_mask(
    motion: np.ndarray, fps: float, smooth_s: float = KINEMATIC_SMOOTH_S
) -> np.ndarray:
    """``(N, F)`` mask of kinematic beats: local minima of the smoothed speed."""
    speed = speed_batch(motion, fps)
    sigma_frames = smooth_s * fps
    if sigma_frames > 0:
        speed = gaussian_filter1d(speed, sigma=sigma_frames, axis=-1, mode="reflect")
    return local_minima(speed)


def kinematic_beats(
    motion: np.ndarray, fps: float, smooth_s: float = KINEMATIC_SMOOTH_S
) -> np.ndarray:
    """Kinematic beat times (seconds) of one ``(F, 25)`` motion: minima of smoothed speed."""
    batch = check_motion_batch(np.asarray(motion)[None])
    mask = kinematic_beat_mask(batch, check_fps(fps), smooth_s)[0]
    return np.flatnonzero(mask) / fps


def clip_beats(beat_times: np.ndarray, frames: int, fps: float) -> np.ndarray:
    """Beat times that fall inside a clip of ``frames`` frames (half a frame past the last)."""
    beats = check_times(beat_times, "beat_times")
    return beats[(beats >= 0) & (beats <= (frames - 0.5) / fps)]


def bas_batch(
    motion: np.ndarray, fps: float, music_beats: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Both BAS directions for ``(N, F, 25)`` at once: ``(music_to_motion, motion_to_music)``."""
    mask = kinematic_beat_mask(motion, fps)
    beats = clip_beats(music_beats, motion.shape[1], fps)
    if beats.size == 0:
        zero = np.zeros(motion.shape[0])
        return zero, zero.copy()
    music_to_motion = gaussian_match(event_distances(mask, fps, beats), sigma).mean(axis=1)
    frame_times = np.arange(motion.shape[1]) / fps
    to_music = gaussian_match(nearest_distance(frame_times, beats), sigma)  # (F,)
    motion_to_music = masked_mean(np.broadcast_to(to_music, mask.shape), mask)
    return music_to_motion, motion_to_music


def beat_alignment_batch(
    motion: np.ndarray, fps: float, condition: AudioCondition, sigma: float
) -> list[BeatAlignment]:
    """BAS in both directions for every candidate of ``(N, F, 25)``, sigma and fps stated."""
    batch = check_motion_batch(motion)
    fps = check_fps(fps)
    finite = np.isfinite(batch).all(axis=(1, 2))
    clean = batch if finite.all() else np.where(finite[:, None, None], batch, 0.0)
    m2m, m2d = bas_batch(clean, fps, condition.beat_times, sigma)
    m2m, m2d = np.where(finite, m2m, 0.0), np.where(finite, m2d, 0.0)
    return [
        BeatAlignment(float(a), float(b), sigma_s=float(sigma), fps=fps)
        for a, b in zip(m2m, m2d, strict=True)
    ]


def beat_alignment(
    motion: np.ndarray, fps: float, condition: AudioCondition, sigma: float
) -> BeatAlignment:
    """BAS in both directions for one ``(F, 25)`` motion against the condition's beats."""
    return beat_alignment_batch(np.asarray(motion)[None], fps, condition, sigma)[0]
