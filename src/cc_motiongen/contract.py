"""The latent contract: every formula of it, once, for NumPy and torch (docs/data.md).

The 25 channels follow :class:`~cc_motiongen.types.MotionDim`. What ties them, stated here
and nowhere else (the encoders, the sanity checker, the projection onto the contract, the
refinement and editing all call these functions):

* the derivative is the central difference in seconds, ``velocity[t] = (position[t+1] -
  position[t-1]) * fps / 2`` inside and one-sided at the two ends (:func:`time_derivative`, as a
  sparse matrix :func:`derivative_operator`); acceleration is the same derivative of velocity;
* jerk is the third finite difference of position with dt = 1/fps, ``diff(p, 3) * fps**3``
  (:func:`jerk_magnitude`), not the derivative taken three times (which reads a jitter at the
  Nyquist rate as zero inside the clip);
* quaternions are unit, (w, x, y, z) and sign-continuous, consecutive dot products >= 0
  (:func:`unit_quaternions`, :func:`sign_continuous`); angular velocity is the world frame's
  ``2 vec(D[q] conj(q))`` (:func:`angular_velocity`);
* curvature is ``a_perp / (|v|^2 + CURVATURE_SPEED_FLOOR^2)``, ``a_perp`` the acceleration
  normal to the velocity (:func:`curvature`);
* phase lies in [0, 1) and completes one cycle per beat; a drop of at least ``wrap_min`` is a
  wrap-around (:func:`phase_wraps`), so the phase unwraps (:func:`unwrap_phase`) and has a rate,
  the least-squares slope of the unwrapped phase (:func:`phase_rate`);
* tension and stability lie in [0, 1], momentum >= 0 (:data:`RANGES`).

Layouts: ``axis`` names the time axis, -2 for time-major ``(..., T, C)`` (the data layer, the
checker) or -1 for channel-first ``(..., C, T)`` (the model); the component axis is the other of
the last two. Phase series are ``(..., T)``. NumPy arrays keep their dtype; torch is imported
only when a tensor is given, so the light layers need no torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, TypeVar

import numpy as np
from scipy import sparse

from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim

if TYPE_CHECKING:
    import torch

Array = TypeVar("Array", "np.ndarray", "torch.Tensor")

CURVATURE_SPEED_FLOOR = 1.0  # m/s; below this speed the curvature is damped, not exploded
SPEED2_FLOOR = 1e-12  # (m/s)^2: the velocity's direction is undefined below it
QUATERNION_NORM_FLOOR = 1e-8  # shorter quaternions are not scaled up to unit length
PHASE_RANGE = (0.0, 1.0)  # half-open: 1.0 is a wrap to 0.0
# The bounded scalar channels: channel -> (low, high), None unbounded.
RANGES: dict[int, tuple[float, float | None]] = {
    MotionDim.TENSION: (0.0, 1.0),
    MotionDim.MOMENTUM: (0.0, None),
    MotionDim.STABILITY: (0.0, 1.0),
}


# ---------------------------------------------------------------- NumPy or torch, one call each


def _axes(x: Array, axis: int) -> tuple[int, int]:
    """(time, component) axes, both negative: ``axis`` -2 is time-major, -1 channel-first."""
    if axis not in (-2, -1):
        raise ShapeError("the contract's time axis is -2 or -1", expected="-2 | -1", found=axis)
    return axis, -3 - axis


def _frames(x: Array, axis: int, start: int | None, stop: int | None) -> Array:
    """``x[start:stop]`` along ``axis``."""
    return x[(slice(None),) * (axis % x.ndim) + (slice(start, stop),)]


def _cat(parts: list, axis: int):
    if isinstance(parts[0], np.ndarray):
        return np.concatenate(parts, axis=axis)
    import torch  # only when given tensors: the light layers (config, data) need no torch

    return torch.cat(parts, dim=axis)


def _sum(x: Array, axis: int, keepdims: bool = False) -> Array:
    if isinstance(x, np.ndarray):
        return np.sum(x, axis=axis, keepdims=keepdims)
    return x.sum(dim=axis, keepdim=keepdims)


def _mean(x: Array, axis: int, keepdims: bool = False) -> Array:
    if isinstance(x, np.ndarray):
        return x.mean(axis=axis, keepdims=keepdims)
    return x.mean(dim=axis, keepdim=keepdims)


def _diff(x: Array, n: int, axis: int) -> Array:
    if isinstance(x, np.ndarray):
        return np.diff(x, n=n, axis=axis)
    import torch

    return torch.diff(x, n=n, dim=axis)


def _where(condition, a, b):
    if isinstance(condition, np.ndarray):
        return np.where(condition, a, b)
    import torch

    return torch.where(condition, a, b)


def _clamp(x: Array, low: float | None, high: float | None) -> Array:
    if isinstance(x, np.ndarray):
        return np.clip(x, low, high)
    return x.clamp(low, high)


def _sqrt(x: Array) -> Array:
    return np.sqrt(x) if isinstance(x, np.ndarray) else x.sqrt()


# ---------------------------------------------------------------- derivatives


def time_derivative(x: Array, fps: float | Array, axis: int = -2) -> Array:
    """The latent contract's derivative along ``axis`` (-2: ``(..., F, C)``, -1: ``(B, C, T)``;
    any axis of NumPy or torch works); ``fps`` may be a broadcastable array (``(B, 1, 1)``)."""
    if x.shape[axis] < 2:
        raise ShapeError("a derivative needs at least 2 frames", expected=">= 2", found=x.shape)
    first = (_frames(x, axis, 1, 2) - _frames(x, axis, 0, 1)) * fps  # one-sided at the ends
    inner = (_frames(x, axis, 2, None) - _frames(x, axis, None, -2)) * (fps / 2.0)  # central
    last = (_frames(x, axis, -1, None) - _frames(x, axis, -2, -1)) * fps
    out = _cat([first, inner, last], axis)
    return out.astype(x.dtype, copy=False) if isinstance(x, np.ndarray) else out


def derivative_operator(frames: int, fps: float) -> sparse.csr_matrix:
    """:func:`time_derivative` as a sparse banded ``(F, F)`` matrix: ``D @ x`` equals it for
    ``x (F, C)`` (one-sided at the two ends, central inside), built from its ``2F`` entries
    alone: O(F) memory for a song of any length."""
    if frames < 2:
        raise ShapeError("a derivative needs at least 2 frames", expected=">= 2", found=frames)
    inner = np.arange(1, frames - 1)
    rows = np.concatenate([[0, 0], inner, inner, [frames - 1, frames - 1]])
    cols = np.concatenate([[0, 1], inner - 1, inner + 1, [frames - 2, frames - 1]])
    half = fps / 2.0
    values = np.concatenate(
        [[-fps, fps], np.full(inner.size, -half), np.full(inner.size, half), [-fps, fps]]
    ).astype(np.float64)
    d = sparse.csr_matrix((values, (rows, cols)), shape=(frames, frames))
    d.sort_indices()
    return d


def jerk_magnitude(position: Array, fps: float, axis: int = -2, eps: float = 0.0) -> Array:
    """``|diff(p, 3) * fps**3|`` per frame of ``position`` (3 components), ``(..., T - 3)``,
    dt = 1/fps: the sanity checker's reading. ``eps`` inside the square root keeps the gradient
    finite at zero jerk (refinement's hinge); the checker's reading uses 0."""
    time, component = _axes(position, axis)
    jerk = _diff(position, 3, time) * fps**3
    squared = _sum(jerk * jerk, component)
    return _sqrt(squared + eps if eps else squared)


# ---------------------------------------------------------------- orientation


def sign_continuous(q: Array, axis: int = -2) -> Array:
    """``q`` with signs flipped along time so consecutive quaternions have dot products >= 0
    (q and -q are one rotation); the first frame keeps its sign."""
    time, component = _axes(q, axis)
    dots = _sum(_frames(q, time, 1, None) * _frames(q, time, None, -1), component)  # (..., T-1)
    if isinstance(dots, np.ndarray):
        steps = (1.0 - 2.0 * (dots < 0)).astype(q.dtype)
        first = np.ones_like(dots[..., :1], dtype=q.dtype)
        signs = np.concatenate([first, np.cumprod(steps, axis=-1)], axis=-1)
        return q * np.expand_dims(signs, component)
    import torch

    flips = (dots < 0).to(q.dtype)
    ones = torch.ones_like(flips[..., :1])
    kept = torch.cat([ones, torch.cumprod(1.0 - 2.0 * flips, -1)], dim=-1)
    return q * kept.unsqueeze(component)


def unit_quaternions(q: Array, axis: int = -2) -> Array:
    """``q`` normalised (lengths floored at :data:`QUATERNION_NORM_FLOOR`) and sign-continuous."""
    _, component = _axes(q, axis)
    if isinstance(q, np.ndarray):
        norm = np.maximum(np.linalg.norm(q, axis=component, keepdims=True), QUATERNION_NORM_FLOOR)
    else:
        import torch

        norm = torch.linalg.vector_norm(q, dim=component, keepdim=True)
        norm = norm.clamp_min(QUATERNION_NORM_FLOOR)
    return sign_continuous(q / norm, axis)


def angular_velocity(q: Array, fps: float, axis: int = -2) -> Array:
    """World-frame angular velocity (rad/s, 3 components) of unit quaternions ``q``:
    ``2 vec(D[q] conj(q)) = 2 (w D[v] - D[w] v - D[v] x v)``."""
    time, component = _axes(q, axis)
    dq = time_derivative(q, fps, axis=time)
    w, v = _frames(q, component, 0, 1), _frames(q, component, 1, None)
    dw, dv = _frames(dq, component, 0, 1), _frames(dq, component, 1, None)
    if isinstance(q, np.ndarray):
        turn = np.cross(dv, v, axis=component)
    else:
        import torch

        turn = torch.linalg.cross(dv, v, dim=component)
    return 2.0 * (w * dv - dw * v - turn)


# ---------------------------------------------------------------- path


def curvature(velocity: Array, acceleration: Array, axis: int = -2) -> Array:
    """The path's curvature vector (1/m): ``a_perp / (|v|^2 + CURVATURE_SPEED_FLOOR^2)``."""
    _, component = _axes(velocity, axis)
    speed2 = _sum(velocity * velocity, component, keepdims=True)
    along = _sum(acceleration * velocity, component, keepdims=True) / _clamp(
        speed2, SPEED2_FLOOR, None
    )
    return (acceleration - along * velocity) / (speed2 + CURVATURE_SPEED_FLOOR**2)


# ---------------------------------------------------------------- phase, (..., T)


def phase_wraps(steps: Array, wrap_min: float) -> Array:
    """Which frame-to-frame phase steps are wrap-arounds: drops of at least ``wrap_min``."""
    return steps <= -wrap_min


def phase_steps(phase: Array, wrap_min: float) -> Array:
    """``(..., T - 1)`` phase change per frame, one cycle added at each wrap-around."""
    steps = _diff(phase, 1, -1)
    return _where(phase_wraps(steps, wrap_min), steps + 1.0, steps)


def unwrap_phase(phase: Array, wrap_min: float) -> Array:
    """``(..., T)`` phase with one cycle added at every wrap-around, counted from the start."""
    wraps = phase_wraps(_diff(phase, 1, -1), wrap_min)
    if isinstance(phase, np.ndarray):
        zero = np.zeros((*phase.shape[:-1], 1))
        return phase + np.concatenate([zero, np.cumsum(wraps, axis=-1)], axis=-1)
    import torch

    cycles = torch.cumsum(wraps.to(phase.dtype), -1)
    return phase + torch.cat([torch.zeros_like(phase[..., :1]), cycles], dim=-1)


def least_squares_slope(u: Array, t: Array, keepdims: bool = False) -> Array:
    """The least-squares slope of ``u (..., T)`` over the times ``t (T,)``. Row-wise sums, not a
    matmul: BLAS would sum differently for one row and for several."""
    tc = t - t.mean()
    return _sum((u - _mean(u, -1, keepdims=True)) * tc, -1, keepdims) / (tc * tc).sum()


def phase_rate(phase: np.ndarray, fps: float, wrap_min: float) -> np.ndarray:
    """``(...,)`` cycles per second: the least-squares slope of the unwrapped phase."""
    return least_squares_slope(unwrap_phase(phase, wrap_min), np.arange(phase.shape[-1]) / fps)


def wrap_phase(cycles: Array) -> Array:
    """``cycles`` modulo one, into [0, 1) (a remainder of a tiny negative rounds to 1.0)."""
    if isinstance(cycles, np.ndarray):
        wrapped = np.mod(cycles, 1.0)
    else:
        import torch

        wrapped = torch.remainder(cycles, 1.0)
    return _where(wrapped >= 1.0, wrapped - 1.0, wrapped)


# ---------------------------------------------------------------- ranges


def into_range(values: Array, channel: int) -> Array:
    """``values`` of a bounded scalar channel (:data:`RANGES`) clamped into its range."""
    low, high = RANGES[channel]
    return _clamp(values, low, high)


def range_excess(values: np.ndarray, low: float, high: float | None) -> np.ndarray:
    """``(N,)`` how far ``(N, T)`` values leave ``[low, high]`` (0 inside; ``high`` None:
    unbounded above)."""
    below = low - values.min(axis=1)
    above = values.max(axis=1) - high if high is not None else np.zeros_like(below)
    return np.maximum(np.maximum(below, above), 0.0)
