"""Per-phrase feature vectors of the motion latent for FID_k / FID_g and Div_k / Div_g.

The dance literature compares generated and real motion in two hand-made feature spaces:
kinetic features (AIST++/FACT's FID_k: per-joint average kinetic energy, horizontal and
vertical, and energy expenditure) and geometric features (Bailando/AIST++'s FID_g: boolean
geometric events counted over time). We have no skeleton, only the 25-channel latent
(:class:`~cc_motiongen.types.MotionDim`), so both are transposed to it. Every feature is
computed per phrase of an ``(N, F, 25)`` batch in float64; the output is ``(N, D)``.
Notation: ``p_t`` root position (m, y up), ``D`` the latent contract's derivative
(:func:`~cc_motiongen.contract.time_derivative`), ``v = D[p]``, ``a = D[v]`` (both *derived* from
position, never the stated velocity and acceleration channels, so an incoherent latent cannot
fake them), ``s_t = |v_t|`` the speed, ``T = F / fps`` the duration, ``mean_t`` / ``std_t`` over
frames (population std).

Kinetic features (``KINETIC_NAMES``, Dk = 12)::

    ke_horizontal      = mean_t ½ (v_x² + v_z²)                        m²/s²
    ke_vertical        = mean_t ½ v_y²                                 m²/s²
    ke_angular         = mean_t ½ ω_t²,  ω_t = fps · 2 atan2(|vec r_t|, |w r_t|),
                         r_t = q̂_{t+1} q̂_t*  (q̂ = q / max(|q|, 1e-12); F - 1 steps)   rad²/s²
    energy_expenditure = mean_t |a_t|²                                 m²/s⁴
    momentum_mean / _std, tension_mean / _std, stability_mean / _std  of those channels
    curvature_mean / _std = mean_t / std_t |κ_t|, κ the curvature channels      1/m

Geometric features (``GEOMETRIC_NAMES``, Dg = 11); a phrase's speed scale is
``σ = max(mean_t s_t, SPEED_FLOOR)`` and its curvature scale
``c = max(mean_t |κ_t|, CURVATURE_FLOOR)`` (the floors make a resting or straight phrase finite)::

    accent_rate            = #accents / T; accent: local max of s (window ±ACCENT_WINDOW_S,
                             prominence ACCENT_PROMINENCE x std_t s, beats.local_maxima) with
                             s_t > ACCENT_LEVEL σ and s_t - min_window s > MIN_RISE σ
    pause_rate             = #onsets of the pause state / T; pause: s_t < PAUSE_LEVEL σ
    speed_minimum_rate     = #kinematic beats / T (minima of the smoothed speed,
                             beats.kinematic_beat_mask: AIST++/Bailando's motion beats) with
                             max_window s - s_t > MIN_RISE σ (no beats from rounding ripples)
    turn_rate              = #onsets of the turn state / T; turn: |ψ_{t+w} - ψ_t| > TURN_ANGLE,
                             ψ the unwrapped heading (yaw of the body's forward axis R(q) e_z
                             about y), w = TURN_WINDOW_S · fps frames (at most F - 1)
    curvature_extreme_rate = #peaks of |κ| (as accents, with c for σ and CURVATURE_LEVEL) / T
    phase_wrap_rate        = #phase wraps / T (a drop >= wrap_min, contract.phase_wraps)
    phase_landing          = #wraps within ±LANDING_TOL_S of a kinematic beat or an accent
                             / max(#wraps, 1)   (0 when the phase never wraps)
    pause_share            = mean_t [s_t < PAUSE_LEVEL σ]
    fast_share             = mean_t [s_t > FAST_LEVEL σ]
    turn_share             = mean over the F - w windows of the turn state
    curve_share            = mean_t [|κ_t| > CURVATURE_LEVEL c]

``KINETIC_STD_FLOOR`` / ``GEOMETRIC_STD_FLOOR`` are the features' resolutions, the floors to pass
to ``stats.normalize_to_reference``. An onset is a frame where a state begins (a state holding
at frame 0 counts as one). Rates are per second. A static pose gives zero kinetic energies,
pause_share 1 and no events. Input must be finite (a :class:`~cc_motiongen.errors.DataError`
names the phrases that are not) and have at least ``MIN_FRAMES`` frames. docs/evaluation.md
says what these proxies cannot say.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from cc_motiongen.contract import phase_wraps, time_derivative
from cc_motiongen.data.latents import quat_conjugate, quat_multiply
from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.beats import (
    check_fps,
    check_motion_batch,
    kinematic_beat_mask,
    local_maxima,
    speed_batch,
)
from cc_motiongen.validation.sanity import NORM_EPS, quaternion_norms

KINETIC_NAMES: tuple[str, ...] = (
    "ke_horizontal",
    "ke_vertical",
    "ke_angular",
    "energy_expenditure",
    "momentum_mean",
    "momentum_std",
    "tension_mean",
    "tension_std",
    "stability_mean",
    "stability_std",
    "curvature_mean",
    "curvature_std",
)
GEOMETRIC_NAMES: tuple[str, ...] = (
    "accent_rate",
    "pause_rate",
    "speed_minimum_rate",
    "turn_rate",
    "curvature_extreme_rate",
    "phase_wrap_rate",
    "phase_landing",
    "pause_share",
    "fast_share",
    "turn_share",
    "curve_share",
)
# The resolution of each feature: a reference standard deviation below it is raised to it by
# normalize_to_reference(..., std_floor=...), so a feature the reference holds constant counts
# deviations in these units instead of exploding (rates: one event in 20 s).
KINETIC_STD_FLOOR = np.array([1e-3, 1e-4, 1e-2, 1e-2] + [1e-3] * 8)
GEOMETRIC_STD_FLOOR = np.array([0.05] * 6 + [0.01] * 5)
MIN_FRAMES = 16
UP, HORIZONTAL = 1, (0, 2)  # y up (the latent's world frame); x and z span the floor
SPEED_FLOOR = 0.01  # m/s: speed scale of a phrase at rest
CURVATURE_FLOOR = 0.01  # 1/m: curvature scale of a straight path
ACCENT_WINDOW_S = 0.1  # half window of a speed / curvature peak
ACCENT_PROMINENCE = 0.5  # x the phrase's std of the series, above the window's minimum
ACCENT_LEVEL = 1.0  # x σ: an accent is faster than the phrase's mean speed
MIN_RISE = 1e-3  # x the scale: least rise of a peak / depth of a dip in its window, so the
# rounding ripples of a constant series (float32: ~1e-6 of the speed) are no events
PAUSE_LEVEL = 0.2  # x σ
FAST_LEVEL = 1.5  # x σ
TURN_ANGLE = np.pi / 4.0  # rad of heading change within TURN_WINDOW_S
TURN_WINDOW_S = 0.5
CURVATURE_LEVEL = 2.0  # x c
LANDING_TOL_S = 0.1


# ---------------------------------------------------------------- input


def check_features_input(
    motion: np.ndarray, fps: float, key: str = "motion"
) -> tuple[np.ndarray, float]:
    """``(N, F >= MIN_FRAMES, 25)`` finite float64 and a valid fps, or a typed error on ``key``."""
    try:
        batch = check_motion_batch(motion, min_frames=MIN_FRAMES)
    except ShapeError as e:
        raise ShapeError(e.message, key=key, expected=e.expected, found=e.found) from e
    finite = np.isfinite(batch).all(axis=(1, 2))
    if not finite.all():
        bad = np.flatnonzero(~finite)
        count = int(batch.size - np.count_nonzero(np.isfinite(batch)))
        raise DataError(
            "motion has non-finite values",
            key=key,
            expected="finite values",
            found=f"{count} NaN/inf in phrases {bad[:10].tolist()}",
        )
    return batch, check_fps(fps)


def _kinematics(motion: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration ``(N, F, 3)``, derived from position."""
    v = time_derivative(motion[..., MotionDim.POSITION], fps)
    return v, time_derivative(v, fps)


def _relative_rotation(motion: np.ndarray) -> np.ndarray:
    """``(N, F - 1, 4)`` rotations ``q̂_{t+1} q̂_t*`` between consecutive unit quaternions."""
    q = motion[..., MotionDim.QUATERNION]
    q = q / np.maximum(quaternion_norms(motion), NORM_EPS)[..., None]
    return quat_multiply(q[:, 1:], quat_conjugate(q[:, :-1]))


def angular_speed(motion: np.ndarray, fps: float) -> np.ndarray:
    """``(N, F - 1)`` rad/s of the frame-to-frame rotation (sign-flip invariant, exact)."""
    r = _relative_rotation(motion)
    return 2.0 * fps * np.arctan2(np.linalg.norm(r[..., 1:], axis=-1), np.abs(r[..., 0]))


def heading(motion: np.ndarray) -> np.ndarray:
    """``(N, F)`` unwrapped yaw (rad) of the body's forward axis ``R(q) e_z`` about y."""
    q = motion[..., MotionDim.QUATERNION]
    w, x, y, z = np.moveaxis(q / np.maximum(quaternion_norms(motion), NORM_EPS)[..., None], -1, 0)
    forward_x, forward_z = 2.0 * (x * z + w * y), 1.0 - 2.0 * (x * x + y * y)
    return np.unwrap(np.arctan2(forward_x, forward_z), axis=1)


# ---------------------------------------------------------------- kinetic


def kinetic_features(motion: np.ndarray, fps: float) -> np.ndarray:
    """``(N, F, 25)`` -> ``(N, 12)`` float64 kinetic features, columns ``KINETIC_NAMES``."""
    motion, fps = check_features_input(motion, fps)
    v, a = _kinematics(motion, fps)
    curvature = np.linalg.norm(motion[..., MotionDim.CURVATURE], axis=-1)
    channels = [motion[..., MotionDim.MOMENTUM], motion[..., MotionDim.TENSION]]
    channels += [motion[..., MotionDim.STABILITY], curvature]
    columns = [
        0.5 * np.mean(np.sum(v[..., HORIZONTAL] ** 2, axis=-1), axis=1),
        0.5 * np.mean(v[..., UP] ** 2, axis=1),
        0.5 * np.mean(angular_speed(motion, fps) ** 2, axis=1),
        np.mean(np.sum(a * a, axis=-1), axis=1),
    ]
    for series in channels:
        columns += [series.mean(axis=1), series.std(axis=1)]
    return np.stack(columns, axis=1)


# ---------------------------------------------------------------- geometric


def onsets(state: np.ndarray) -> np.ndarray:
    """``(N,)`` number of frames where a boolean ``(N, F)`` state begins (frame 0 included)."""
    return state[:, 0].astype(np.int64) + np.sum(state[:, 1:] & ~state[:, :-1], axis=1)


def _window(fps: float) -> tuple[int, int]:
    """Half window and window size, in frames, of a peak or a dip (``ACCENT_WINDOW_S``)."""
    half = max(1, round(ACCENT_WINDOW_S * fps))
    return half, 2 * half + 1


def _peaks(x: np.ndarray, scale: np.ndarray, level: float, fps: float) -> np.ndarray:
    """``(N, F)`` local maxima of ``x`` above ``level x scale`` that rise ``MIN_RISE x scale``.

    ``beats.local_maxima`` measures prominence against the phrase's std, which rounding noise
    of a constant series also has; the rise floor relative to the scale ``(N, 1)`` rejects that.
    """
    half, size = _window(fps)
    rise = x - minimum_filter1d(x, size=size, axis=1, mode="nearest")
    return (
        local_maxima(x, half, ACCENT_PROMINENCE) & (x > level * scale) & (rise > MIN_RISE * scale)
    )


def _dips(x: np.ndarray, mask: np.ndarray, scale: np.ndarray, fps: float) -> np.ndarray:
    """The minima of ``mask`` that lie ``MIN_RISE x scale`` below their window's maximum."""
    depth = maximum_filter1d(x, size=_window(fps)[1], axis=1, mode="nearest") - x
    return mask & (depth > MIN_RISE * scale)


def turn_state(motion: np.ndarray, fps: float) -> np.ndarray:
    """``(N, F - w)``: the heading turns by more than ``TURN_ANGLE`` within the next w frames."""
    w = min(max(1, round(TURN_WINDOW_S * fps)), motion.shape[1] - 1)
    psi = heading(motion)
    return np.abs(psi[:, w:] - psi[:, :-w]) > TURN_ANGLE


def phase_landing(
    motion: np.ndarray, events: np.ndarray, fps: float, wrap_min: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(N,)`` wrap counts and the fraction of wraps within ``LANDING_TOL_S`` of an event."""
    wraps = phase_wraps(np.diff(motion[..., MotionDim.PHASE], axis=1), wrap_min)  # (N, F - 1)
    size = 2 * round(LANDING_TOL_S * fps) + 1
    near = maximum_filter1d(events.astype(np.uint8), size=size, axis=1, mode="constant") > 0
    count = wraps.sum(axis=1)
    landed = np.sum(wraps & near[:, 1:], axis=1)
    return count, landed / np.maximum(count, 1)


def geometric_features(motion: np.ndarray, fps: float, wrap_min: float = 0.5) -> np.ndarray:
    """``(N, F, 25)`` -> ``(N, 11)`` float64 event features, columns ``GEOMETRIC_NAMES``."""
    motion, fps = check_features_input(motion, fps)
    duration = motion.shape[1] / fps
    speed = speed_batch(motion, fps)  # (N, F)
    sigma = np.maximum(speed.mean(axis=1, keepdims=True), SPEED_FLOOR)
    kappa = np.linalg.norm(motion[..., MotionDim.CURVATURE], axis=-1)
    c = np.maximum(kappa.mean(axis=1, keepdims=True), CURVATURE_FLOOR)
    accents = _peaks(speed, sigma, ACCENT_LEVEL, fps)
    minima = _dips(speed, kinematic_beat_mask(motion, fps), sigma, fps)
    pause, turning = speed < PAUSE_LEVEL * sigma, turn_state(motion, fps)
    wraps, landing = phase_landing(motion, accents | minima, fps, wrap_min)
    columns = [
        accents.sum(axis=1) / duration,
        onsets(pause) / duration,
        minima.sum(axis=1) / duration,
        onsets(turning) / duration,
        _peaks(kappa, c, CURVATURE_LEVEL, fps).sum(axis=1) / duration,
        wraps / duration,
        landing,
        pause.mean(axis=1),
        (speed > FAST_LEVEL * sigma).mean(axis=1),
        turning.mean(axis=1),
        (kappa > CURVATURE_LEVEL * c).mean(axis=1),
    ]
    return np.stack(columns, axis=1).astype(np.float64)


def phrase_features(
    motions: Sequence[np.ndarray], fps: float, wrap_min: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Kinetic ``(N, 12)`` and geometric ``(N, 11)`` features of phrases of any lengths.

    ``motions`` holds ``(F_i, 25)`` arrays; phrases of equal length are computed as one batch
    and the rows come back in the input order. Errors name the phrase by its index.
    """
    arrays = [np.asarray(m) for m in motions]
    kinetic = np.empty((len(arrays), len(KINETIC_NAMES)))
    geometric = np.empty((len(arrays), len(GEOMETRIC_NAMES)))
    for i, m in enumerate(arrays):  # each phrase checked alone, so an error names its index
        if m.ndim != 2:
            raise ShapeError("a phrase must be (F, 25)", key=f"motions[{i}]", found=m.shape)
        check_features_input(m[None], fps, key=f"motions[{i}]")
    by_length: dict[int, list[int]] = {}
    for i, m in enumerate(arrays):
        by_length.setdefault(m.shape[0], []).append(i)
    for rows in by_length.values():
        batch = np.stack([arrays[i] for i in rows])
        kinetic[rows] = kinetic_features(batch, fps)
        geometric[rows] = geometric_features(batch, fps, wrap_min)
    return kinetic, geometric
