"""The encoder side of the latent contract (its formulas: :mod:`cc_motiongen.contract`),
shared by every encoder, and the quaternion algebra of the package.

The built-in corpus (:mod:`cc_motiongen.data.synthetic`) and the BVH encoder
(:mod:`cc_motiongen.data.mocap`) both end in :func:`assemble_latent`, which derives every
dependent channel the same way, so the contract holds by construction:

* world frame: metres, seconds, y up (the BVH convention);
* velocity = ``time_derivative(position, fps)`` and acceleration = ``time_derivative(velocity)``
  (central differences in seconds, one-sided at the ends), computed per phrase;
* orientation: unit quaternion (w, x, y, z), sign-continuous (consecutive dot products >= 0);
* angular velocity (rad/s, world frame) = ``2 * vec(D[q] * conj(q))``, D = ``time_derivative``;
* curvature (1/m): the path's curvature vector ``a_perp / (|v|^2 + CURVATURE_SPEED_FLOOR^2)``
  (``contract.CURVATURE_SPEED_FLOOR``),
  ``a_perp`` the acceleration normal to the velocity; the floor keeps it finite at rest;
* tension in [0, 1] (0 curled, 1 fully extended), momentum >= 0 in m^2/s^2 (kinetic energy per
  kilogram), stability in [0, 1] (1 = centre of mass over the support), phase in [0, 1) with one
  cycle per beat, channels 23-24 reserved (zeros).
"""

from __future__ import annotations

import numpy as np

from cc_motiongen.contract import (
    angular_velocity,
    curvature,
    sign_continuous,
    time_derivative,
    unit_quaternions,
    wrap_phase,
)
from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


# ---------------------------------------------------------------- quaternions (w, x, y, z)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of ``(..., 4)`` quaternions."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``(..., 4)`` rotation by ``angle`` (radians) about unit ``axis`` ``(..., 3)``."""
    half = 0.5 * np.asarray(angle)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """``(..., 4)`` from rotation vectors ``(..., 3)`` (axis times angle)."""
    angle = np.linalg.norm(rotvec, axis=-1)
    axis = rotvec / np.maximum(angle, 1e-12)[..., None]
    return quat_from_axis_angle(axis, angle)


def integrate_angular_velocity(
    omega: np.ndarray, dt: float, q0: np.ndarray = IDENTITY
) -> np.ndarray:
    """``(F, 4)`` orientations from world-frame angular velocity ``(F, 3)`` rad/s.

    Each step applies the exact rotation ``exp(omega_t dt)`` on the left (world frame).
    """
    steps = quat_from_rotvec(omega[:-1] * dt).tolist()
    w, x, y, z = (float(c) for c in quat_normalize(q0))
    out = [(w, x, y, z)]
    for sw, sx, sy, sz in steps:  # a product chain: scalar floats beat tiny numpy calls
        w, x, y, z = (
            sw * w - sx * x - sy * y - sz * z,
            sw * x + sx * w + sy * z - sz * y,
            sw * y - sx * z + sy * w + sz * x,
            sw * z + sx * y - sy * x + sz * w,
        )
        out.append((w, x, y, z))
    return sign_continuous(quat_normalize(np.array(out)))


# ---------------------------------------------------------------- other contract channels


def phase_from_beats(times: np.ndarray, beat_times: np.ndarray) -> np.ndarray:
    """Beat phase in [0, 1) at ``times``: 0 on each beat, linear between beats.

    Outside the beats the first and last periods are extrapolated, so phase keeps advancing.
    """
    beats = np.asarray(beat_times, dtype=np.float64)
    if beats.size < 2:
        raise ShapeError("phase needs at least two beats", expected=">= 2", found=beats.size)
    k = np.clip(np.searchsorted(beats, times, side="right") - 1, 0, beats.size - 2)
    cycles = k + (times - beats[k]) / (beats[k + 1] - beats[k])
    return np.mod(cycles, 1.0)


def assemble_latent(
    position: np.ndarray,
    quaternion: np.ndarray,
    tension: np.ndarray,
    momentum: np.ndarray,
    stability: np.ndarray,
    phase: np.ndarray,
    fps: float,
) -> np.ndarray:
    """The ``(F, 25)`` float32 latent; velocity, acceleration, angular velocity and curvature
    are derived here by the contract, so no encoder can get them inconsistent."""
    frames = position.shape[0]
    if position.shape != (frames, 3) or quaternion.shape != (frames, 4):
        raise ShapeError(
            "position must be (F, 3) and quaternion (F, 4)",
            expected=f"({frames}, 3), ({frames}, 4)",
            found=(position.shape, quaternion.shape),
        )
    q = unit_quaternions(np.asarray(quaternion, np.float64))
    velocity = time_derivative(position, fps)
    acceleration = time_derivative(velocity, fps)
    out = np.zeros((frames, MotionDim.CHANNELS))
    out[:, MotionDim.POSITION] = position
    out[:, MotionDim.VELOCITY] = velocity
    out[:, MotionDim.ACCELERATION] = acceleration
    out[:, MotionDim.QUATERNION] = q
    out[:, MotionDim.ANGULAR_VELOCITY] = angular_velocity(q, fps)
    out[:, MotionDim.TENSION] = tension
    out[:, MotionDim.MOMENTUM] = momentum
    out[:, MotionDim.CURVATURE] = curvature(velocity, acceleration)
    out[:, MotionDim.STABILITY] = stability
    out[:, MotionDim.PHASE] = wrap_phase(phase)
    out = out.astype(np.float32)
    out[:, MotionDim.PHASE] = wrap_phase(out[:, MotionDim.PHASE])  # 1 - 1e-9 is 1.0 in float32
    return out
