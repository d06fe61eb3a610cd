"""The one projection onto the latent contract, in the sampling loop and in refinement.

The x0 clamp (``clamp.py``) bounds every channel; :class:`ContractProjection` goes
further and moves motion onto the latent contract (its formulas: :mod:`cc_motiongen.contract`),
batched over candidates, on the motion's device, channel-first ``(B, 25, T)``. The sampler
applies it to every step's x0 estimate (:meth:`ContractProjection.normalised`) and to the
drawn motion; refinement (``inference/refine.py``) to its anchor and to its result:

* quaternions normalised and sign-continuous (consecutive dot products >= 0);
* position, velocity, acceleration replaced by the nearest coherent triple in the std-weighted
  least squares of :class:`CoherentProjection` (its factorisation applied as one dense linear
  map per axis, one ``bmm`` per candidate so that a candidate's rounding does not depend on its
  batch), or, with ``keep_position``, the stated position kept and the derivatives rebuilt from
  it; velocity and acceleration are then exactly ``time_derivative`` of position and velocity;
* angular velocity ``2 vec(D[q] conj(q))`` of the projected quaternion, curvature
  ``a_perp / (|v|^2 + 1)`` of the projected derivatives, its magnitude held within
  ``sanity.curvature_max``;
* tension and stability clamped into [0, 1], momentum to >= 0;
* phase unwrapped, every backward step held, and with a tempo its least-squares rate pulled into
  ``tempo / 60 * (1 +- PHASE_RATE_TARGET * phase_rate_tol)``, then wrapped into [0, 1).

The projection is idempotent up to float rounding and leaves ground truth unchanged up to it
(tests/model/test_contract.py). What it cannot give (jerk, rotation step size, ``max_abs`` of a
derivative of a jerky position) remains the model's to pass (docs/inference.md).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager, nullcontext

import numpy as np
import torch
from scipy import sparse
from scipy.sparse.linalg import splu
from torch import Tensor

from cc_motiongen.config import SanityConfig
from cc_motiongen.contract import (
    RANGES,
    angular_velocity,
    curvature,
    derivative_operator,
    least_squares_slope,
    phase_steps,
    time_derivative,
    unit_quaternions,
    wrap_phase,
)
from cc_motiongen.errors import ShapeError
from cc_motiongen.model.clamp import Clip
from cc_motiongen.types import MotionDim

SCALE_FLOOR = 1e-3  # smallest channel scale, so a constant channel is not blown up
PHASE_STEP_CAP = 0.999  # of the longest forward phase step that cannot read as backward
PHASE_RATE_TARGET = 0.5  # pull the phase rate within this fraction of sanity.phase_rate_tol
CURVATURE_MARGIN = 1e-3  # relative: held curvature sits this far inside the sanity bound
MAP_CACHE = 8  # (frames, fps, device, dtype) linear maps kept
DENSE_MAX_FRAMES = 512  # longer motions (a whole song) use the sparse factorisation, O(frames)


@contextmanager
def one_thread() -> Iterator[None]:
    """Run tiny CPU tensors on one intra-op thread (restored afterwards): on a busy CPU, thread
    hand-offs cost more than these kernels (refinement and the projection; figures in
    docs/inference.md)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def channel_scale(motion: np.ndarray | None, scale: np.ndarray | None) -> np.ndarray:
    """Per-channel scale ``(25,)``: the given one (the data's std) or the sample's own std."""
    if scale is None and motion is None:
        raise ShapeError("a channel scale needs a scale or a motion", expected="(25,)")
    raw = np.asarray(motion, np.float64).std(axis=0) if scale is None else np.asarray(scale)
    if raw.shape != (MotionDim.CHANNELS,):
        raise ShapeError("channel scale must be (25,)", found=raw.shape)
    return np.maximum(raw.astype(np.float64), SCALE_FLOOR)


class CoherentProjection:
    """The nearest coherent (position, velocity, acceleration) in a scaled metric.

    Per axis, ``p = argmin |p - p0|^2 / s_p^2 + |D p - v0|^2 / s_v^2 + |D^2 p - a0|^2 / s_a^2``
    then ``v = D p``, ``a = D^2 p``: a weighted least-squares (Euclidean) projection onto the
    motions that obey the contract, so a coherent motion is its own projection and every stated
    channel counts by its own scale. With the data's std as scales (the model's normalised
    units) this is the maximum-likelihood coherent motion under equal normalised errors. The
    normal equations are sparse and banded; they are factorised once per (frames, fps, scale).
    """

    def __init__(self, frames: int, fps: float, scale: np.ndarray) -> None:
        d = derivative_operator(frames, fps)
        d2 = (d @ d).tocsr()
        s_p, s_v, s_a = (
            scale[g] for g in (MotionDim.POSITION, MotionDim.VELOCITY, MotionDim.ACCELERATION)
        )
        self.d, self.d2 = d, d2
        self.w_v, self.w_a = (s_p / s_v) ** 2, (s_p / s_a) ** 2  # (3,) per axis
        eye = sparse.identity(frames, format="csc")
        gram_v, gram_a = (d.T @ d).tocsc(), (d2.T @ d2).tocsc()
        self.solvers = [
            splu((eye + wv * gram_v + wa * gram_a).tocsc()).solve
            for wv, wa in zip(self.w_v, self.w_a, strict=True)
        ]

    def __call__(
        self, p0: np.ndarray, v0: np.ndarray, a0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coherent ``(p, v, a)``, each ``(F, 3)``, nearest to the stated ones."""
        rhs = p0 + self.w_v * (self.d.T @ v0) + self.w_a * (self.d2.T @ a0)
        p = np.stack([solve(rhs[:, i]) for i, solve in enumerate(self.solvers)], axis=1)
        return p, self.d @ p, self.d2 @ p

    def position_map(self) -> np.ndarray:
        """``(3, 3F, F)`` float64: per axis ``i``, ``[p0 | v0 | a0] @ map[i]`` is the projected
        position ``p`` (rows ``(F,)`` each): the factorisation applied to the identity."""
        dt, d2t = self.d.T.toarray(), self.d2.T.toarray()
        eye = np.eye(dt.shape[0])
        maps = []
        for i, solve in enumerate(self.solvers):  # p = A^-1 (p0 + w_v D^T v0 + w_a D2^T a0)
            blocks = (solve(eye), self.w_v[i] * solve(dt), self.w_a[i] * solve(d2t))
            maps.append(np.concatenate([b.T for b in blocks], axis=0))
        return np.stack(maps)


# ---------------------------------------------------------------- phase steps and bounds, time last


def monotone_steps(phase: Tensor, wrap_min: float) -> Tensor:
    """``(..., T)`` forward steps (the first 0): every backward step held (running maximum),
    each step capped just below ``1 - wrap_min`` (a longer one would wrap into a drop that the
    checker reads as backward)."""
    steps = torch.cat([torch.zeros_like(phase[..., :1]), phase_steps(phase, wrap_min)], dim=-1)
    held = torch.cummax(torch.cumsum(steps, -1), dim=-1).values
    cap = (1.0 - wrap_min) * PHASE_STEP_CAP
    return torch.diff(held, dim=-1, prepend=held[..., :1]).clamp_max(cap)


def steps_at_rate(steps: Tensor, low: float, high: float, cap: float) -> Tensor:
    """``(..., T)`` monotone steps (first 0) whose least-squares phase slope (cycles per frame)
    lies in ``[low, high]``: a slope above is scaled down (steps stay >= 0), one below gets a
    constant added to every step (a ramp adds its slope exactly); inside, steps are kept."""
    t = torch.arange(steps.shape[-1], dtype=steps.dtype, device=steps.device)
    slope = least_squares_slope(torch.cumsum(steps, -1), t, keepdims=True)
    scale = torch.where(slope > high, high / slope.clamp_min(1e-30), torch.ones_like(slope))
    ramp = torch.where(slope < low, low - slope, torch.zeros_like(slope))
    moved = (steps * scale + ramp * (t > 0).to(steps.dtype)).clamp_max(cap)
    inside = (slope >= low) & (slope <= high)
    return torch.where(inside, steps, moved)


def held_norm(value: Tensor, bound: float) -> Tensor:
    """``(..., 3, T)`` vectors scaled down where their magnitude exceeds ``bound``."""
    norm = torch.linalg.vector_norm(value, dim=-2, keepdim=True)
    return value * (bound / norm.clamp_min(bound)).clamp_max(1.0)


class ContractProjection:
    """The latent contract's projection of ``(B, 25, T)`` motion (see the module docstring).

    ``motion_mean``/``motion_std`` ``(25,)`` are the normaliser's: the std is the metric of the
    coherent triple (normalised units), and :meth:`normalised` wraps the projection for the
    sampler's normalised x0 estimates. Refinement, which works in physical units alone, passes
    its own metric as ``motion_std`` and None as the mean. Linear maps are built once per
    (frames, fps, device, dtype).
    """

    def __init__(self, sanity: SanityConfig, motion_mean, motion_std) -> None:
        self.sanity = sanity
        self.std = np.asarray(motion_std, np.float64).reshape(-1)
        self.mean = None if motion_mean is None else np.asarray(motion_mean, np.float64).ravel()
        shapes = {self.std.shape, self.std.shape if self.mean is None else self.mean.shape}
        if shapes != {(MotionDim.CHANNELS,)}:
            raise ShapeError(
                "the projection needs one mean and std per motion channel",
                expected=(MotionDim.CHANNELS,),
                found=sorted(shapes),
            )
        self.scale = channel_scale(None, self.std)
        self._maps: dict[tuple, Tensor] = {}

    def position_map(self, frames: int, fps: float, like: Tensor) -> Tensor:
        """``(3, 3F, F)`` map of :meth:`CoherentProjection.position_map` on ``like``'s device."""
        key = (frames, float(fps), like.device, like.dtype)
        if key not in self._maps:
            if len(self._maps) >= MAP_CACHE:
                self._maps.clear()
            maps = CoherentProjection(frames, fps, self.scale).position_map()
            self._maps[key] = torch.as_tensor(maps).to(like.device, like.dtype)
        return self._maps[key]

    def physical(
        self, x: Tensor, fps: float, tempo: float | None = None, keep_position: bool = False
    ) -> Tensor:
        """Projected copy of physical ``(B, 25, T)`` motion at ``fps`` (tempo in bpm or None).
        ``keep_position``: the stated position is kept and its derivatives rebuilt from it (what
        refinement needs after its gradient moved the position), instead of the nearest
        coherent triple."""
        if x.ndim != 3 or x.shape[1] != MotionDim.CHANNELS or x.shape[2] < 4:
            raise ShapeError(
                "the contract projection expects (B, 25, T >= 4) motion",
                expected="(B, 25, T)",
                found=tuple(x.shape),
            )
        cfg = self.sanity
        out = x.clone()
        quat = unit_quaternions(x[:, MotionDim.QUATERNION], axis=-1)
        out[:, MotionDim.QUATERNION] = quat
        out[:, MotionDim.ANGULAR_VELOCITY] = angular_velocity(quat, fps, axis=-1)
        position = x[:, MotionDim.POSITION] if keep_position else self.positions(x, fps)
        velocity = time_derivative(position, fps, axis=-1)  # (B, 3, F)
        acceleration = time_derivative(velocity, fps, axis=-1)
        for group, value in zip(_TRIPLE, (position, velocity, acceleration), strict=True):
            out[:, group] = value
        bound = cfg.curvature_max * (1.0 - CURVATURE_MARGIN)
        out[:, MotionDim.CURVATURE] = held_norm(curvature(velocity, acceleration, axis=-1), bound)
        for channel, (low, high) in RANGES.items():
            out[:, channel] = x[:, channel].clamp(low, high)
        out[:, MotionDim.PHASE] = self.phase(x[:, MotionDim.PHASE], fps, tempo)
        return out

    def positions(self, x: Tensor, fps: float) -> Tensor:
        """The coherent positions ``(B, 3, T)`` of physical ``x (B, 25, T)``: a dense map
        product up to :data:`DENSE_MAX_FRAMES` frames (a phrase in the sampling loop), the
        sparse solve beyond (a stitched song: the dense map of 1844 frames took 2.5 s)."""
        frames = x.shape[2]
        if frames > DENSE_MAX_FRAMES:
            solve = CoherentProjection(frames, fps, self.scale)
            solved = [solve(*(x[b, g].T.double().cpu().numpy() for g in _TRIPLE))[0].T
                      for b in range(x.shape[0])]  # fmt: skip
            return torch.as_tensor(np.stack(solved)).to(x.device, x.dtype)
        stated = torch.cat([x[:, g] for g in _TRIPLE], dim=-1)  # (B, 3, 3F)
        maps = self.position_map(frames, fps, x)  # (3, 3F, F)
        # One product per candidate, not one for the batch: a GEMM's rounding depends on its
        # row count, and candidate k must not change with the candidates drawn beside it.
        rows = [torch.bmm(stated[b : b + 1].transpose(0, 1), maps) for b in range(x.shape[0])]
        return torch.cat(rows, dim=1).transpose(0, 1)

    def time_major(self, motion: np.ndarray, fps: float, tempo: float | None) -> np.ndarray:
        """:meth:`physical` of time-major ``(n, F, 25)`` NumPy motion, float32 out."""
        x = torch.as_tensor(np.ascontiguousarray(np.swapaxes(motion, 1, 2)))
        with torch.no_grad():
            out = self.physical(x, fps, tempo).numpy()
        return np.ascontiguousarray(np.swapaxes(out, 1, 2), dtype=np.float32)

    def phase(self, phase: Tensor, fps: float, tempo: float | None) -> Tensor:
        """``(B, T)`` phase: monotone between wraps, at the beat rate with a tempo, in [0, 1)."""
        wrap_min = self.sanity.phase_wrap_min
        steps = monotone_steps(phase, wrap_min)
        if tempo is not None:
            rate = tempo / 60.0 / fps  # cycles per frame
            slack = PHASE_RATE_TARGET * self.sanity.phase_rate_tol
            cap = (1.0 - wrap_min) * PHASE_STEP_CAP
            steps = steps_at_rate(steps, rate * (1 - slack), rate * (1 + slack), cap)
        return wrap_phase(phase[..., :1] + torch.cumsum(steps, -1))

    def normalised(self, frames: int, fps: float, tempo: float | None = None) -> Clip:
        """The in-loop projection of normalised x0 estimates ``(B, 25, frames)`` at ``fps``."""
        if self.mean is None:
            raise ShapeError("normalised x0 needs the normaliser's mean", key="motion_mean")
        units = (self.mean, self.std)
        cache: dict[tuple, tuple[Tensor, Tensor]] = {}

        def project(x0: Tensor) -> Tensor:
            if x0.ndim != 3 or x0.shape[2] != frames:
                raise ShapeError(
                    "x0 estimate does not have the projection's frames",
                    expected=f"(B, 25, {frames})",
                    found=tuple(x0.shape),
                )
            key = (x0.device, x0.dtype)
            if key not in cache:
                cache[key] = tuple(  # type: ignore[assignment]
                    torch.as_tensor(v).to(x0.device, x0.dtype)[:, None] for v in units
                )
            mean, std = cache[key]
            with one_thread() if x0.device.type == "cpu" else nullcontext():
                return (self.physical(x0 * std + mean, fps, tempo) - mean) / std

        return project


_TRIPLE = (MotionDim.POSITION, MotionDim.VELOCITY, MotionDim.ACCELERATION)


def chain(*clips: Clip | None) -> Clip | None:
    """One x0 hook applying ``clips`` in order (None entries skipped; all None: None)."""
    present = [c for c in clips if c is not None]
    if not present:
        return None
    if len(present) == 1:
        return present[0]

    def applied(x0: Tensor) -> Tensor:
        for clip in present:
            x0 = clip(x0)
        return x0

    return applied
