"""The first stage of proximal refinement: the least smoothing that meets the jerk and
rotation-step bounds.

An under-trained denoiser leaves high-frequency residue in its samples: harmless to the eye at
the scale of the motion, fatal to a third derivative (jerk grows with the cube of frequency).
Gradient steps against a jerk hinge remove it slowly; a low-pass filter removes it at once. So
before the L-BFGS stage of :mod:`cc_motiongen.inference.proximal`, the sample is projected onto
the set of trajectories whose jerk and largest frame-to-frame rotation are within the checker's
bounds by the *weakest* Gaussian filter that gets there (a model trained longer, or with the
structure-aware losses, has a smooth path but can still turn its orientation in jumps, which
gradient steps on the rotation hinge did not undo). Widths are tried in :data:`SIGMAS_S`,
smallest first; position, velocity, acceleration, the sign-aligned quaternion (renormalised
after) and the angular velocity are filtered with the same width; the refiner's projection then
makes the derivatives coherent with position (the nearest coherent triple, weighing all three).
Channels that no other rule ties (angular velocity, tension, momentum, curvature, stability) are
clamped inside the global bound first.

Phase is projected onto the tempo: with a known tempo, ``phase(t) = offset + t * tempo / 60``
(mod 1) with the offset that best fits the sample's own phase (circular mean), which is
monotone and runs at the tempo's rate by construction. Without a tempo it is left to the
refiner's monotone projection. Nothing here loosens a check: the result is re-checked by the
same sanity checker, and kept only if it passes (``Assessor.refine``, inference/select.py).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from cc_motiongen.config import SanityConfig
from cc_motiongen.contract import jerk_magnitude, unit_quaternions, wrap_phase
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.sanity import max_rotation_deg, quaternion_norms

BOUND_MARGIN = 1e-3  # relative: clamped values sit this far inside the bound
FREE_CHANNELS = np.r_[MotionDim.ANGULAR_VELOCITY, 16:22, MotionDim.RESERVED]
SMOOTHED_GROUPS = (
    MotionDim.POSITION,
    MotionDim.VELOCITY,
    MotionDim.ACCELERATION,
    MotionDim.QUATERNION,
    MotionDim.ANGULAR_VELOCITY,
)
SIGMAS_S = (0.0, 0.033, 0.05, 0.067, 0.1, 0.133, 0.2)  # filter widths tried, seconds


def jerk_values(position: np.ndarray, fps: float, quantile: float) -> tuple[float, float]:
    """(max, quantile) of the jerk magnitude of ``(F, 3)`` position: the checker's reading
    (:func:`cc_motiongen.contract.jerk_magnitude`, the third difference)."""
    mag = jerk_magnitude(position, fps)
    return float(mag.max()), float(np.percentile(mag, quantile))


def rotation_step_deg(motion: np.ndarray) -> float:
    """The largest frame-to-frame rotation of ``(F, 25)`` motion in degrees, as the checker
    measures it."""
    batch = motion[None]
    return float(max_rotation_deg(batch, quaternion_norms(batch))[0])


def tempo_phase(phase: np.ndarray, fps: float, tempo: float) -> np.ndarray:
    """Phase at the tempo's rate with the offset closest to ``phase`` (circular mean)."""
    t = np.arange(phase.shape[0]) / fps
    ramp = t * tempo / 60.0
    angle = 2 * np.pi * (phase - ramp)
    offset = np.arctan2(np.mean(np.sin(angle)), np.mean(np.cos(angle))) / (2 * np.pi)
    return wrap_phase(offset + ramp)


def low_pass(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian filter of ``(F, C)`` along time with point-reflected ends (``2 x[0] - x[k]``).

    Plain edge modes hold or mirror the end value, which bends the path to zero velocity there
    and makes the acceleration at the ends spike; point reflection keeps the end's slope.
    """
    pad = min(int(4 * sigma) + 1, x.shape[0] - 1)
    if pad < 1:
        return x
    head = 2 * x[:1] - x[pad:0:-1]
    tail = 2 * x[-1:] - x[-2 : -pad - 2 : -1]
    padded = np.concatenate([head, x, tail])
    return gaussian_filter1d(padded, sigma, axis=0, mode="nearest")[pad:-pad]


def smooth(motion: np.ndarray, fps: float, sigma_s: float) -> np.ndarray:
    """``motion`` with position, velocity, acceleration, quaternion and angular velocity
    Gaussian-filtered (width in seconds). Coherence of the derivatives is left to the
    refiner's projection, which weighs the stated position against the stated derivatives."""
    x = np.asarray(motion, dtype=np.float64).copy()
    x[:, MotionDim.QUATERNION] = unit_quaternions(x[:, MotionDim.QUATERNION])
    if sigma_s > 0:
        sigma = sigma_s * fps
        for group in SMOOTHED_GROUPS:
            x[:, group] = low_pass(x[:, group], sigma)
        x[:, MotionDim.QUATERNION] = unit_quaternions(x[:, MotionDim.QUATERNION])
    return x


def bound_free_channels(motion: np.ndarray, max_abs: float) -> np.ndarray:
    """Channels no derivative or unit-norm rule ties to others (angular velocity, tension,
    momentum, curvature, stability, reserved) clamped inside the global bound: resampling from
    the draw grid can overshoot the sampler's clamp by a little."""
    x = np.asarray(motion, dtype=np.float64).copy()
    limit = max_abs * (1.0 - BOUND_MARGIN)
    x[:, FREE_CHANNELS] = np.clip(x[:, FREE_CHANNELS], -limit, limit)
    return x


def least_smoothing(
    motion: np.ndarray, fps: float, sanity: SanityConfig, tempo: float | None = None
) -> tuple[np.ndarray, float]:
    """The least-smoothed version of ``motion`` whose jerk and rotation steps pass (else the
    smoothest tried), with the width used; phase projected onto the tempo when it is known."""
    best, width = motion, SIGMAS_S[-1]
    bounded = bound_free_channels(motion, sanity.max_abs)
    for sigma_s in SIGMAS_S:
        candidate = smooth(bounded, fps, sigma_s)
        jmax, jq = jerk_values(candidate[:, MotionDim.POSITION], fps, sanity.jerk_quantile)
        best, width = candidate, sigma_s
        jerk_ok = jmax <= sanity.jerk_max and jq <= sanity.jerk_percentile
        if jerk_ok and rotation_step_deg(candidate) <= sanity.quat_max_angle_deg:
            break
    if tempo is not None and tempo > 0:
        best[:, MotionDim.PHASE] = tempo_phase(best[:, MotionDim.PHASE], fps, tempo)
    return best, width
