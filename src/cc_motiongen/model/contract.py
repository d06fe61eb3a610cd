"""The latent contract as a projection, in the sampling loop and in refinement.

The x0 clamp (``clamp.py``) bounds every channel; :class:`ContractProjection` goes
further and moves an x0 estimate onto the latent contract (``types.py``), batched over
candidates, on the estimate's device, channel-first ``(B, 25, T)``:

* quaternions normalised and sign-continuous (consecutive dot products >= 0);
* position, velocity, acceleration replaced by the nearest coherent triple in the std-weighted
  least squares of :class:`CoherentProjection` (the same solver refinement uses; here its
  factorisation is applied as one dense linear map per axis, one ``bmm`` per candidate so that a
  candidate's rounding does not depend on its batch);
  velocity and acceleration are then exactly ``time_derivative`` of position and velocity;
* angular velocity ``2 vec(D[q] conj(q))`` of the projected quaternion, curvature
  ``a_perp / (|v|^2 + 1)`` of the projected derivatives (``data/latents.py``), its magnitude
  held within ``sanity.curvature_max``;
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
from cc_motiongen.errors import ShapeError
from cc_motiongen.model.clamp import Clip
from cc_motiongen.types import MotionDim, time_derivative

SCALE_FLOOR = 1e-3  # smallest channel scale, so a constant channel is not blown up
PHASE_STEP_CAP = 0.999  # of the longest forward phase step that cannot read as backward
PHASE_RATE_TARGET = 0.5  # pull the phase rate within this fraction of sanity.phase_rate_tol
CURVATURE_MARGIN = 1e-3  # relative: held curvature sits this far inside the sanity bound
CURVATURE_SPEED_FLOOR = 1.0  # m/s, as data/latents.py (which the model layer cannot import)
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


def derivative_operator(frames: int, fps: float) -> sparse.csr_matrix:
    """The latent contract's derivative as a sparse banded ``(F, F)`` matrix: ``D @ x`` equals
    :func:`cc_motiongen.types.time_derivative` of ``x (F, C)`` (one-sided at the two ends,
    central inside), built from its ``2F`` entries alone: O(F) memory for a song of any length.
    """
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


# ---------------------------------------------------------------- the contract, time last


def unit_quaternions(q: Tensor) -> Tensor:
    """``(..., 4, T)`` normalised and sign-aligned along time (consecutive dots >= 0)."""
    q = q / torch.linalg.vector_norm(q, dim=-2, keepdim=True).clamp_min(1e-8)
    flips = torch.sum(q[..., 1:] * q[..., :-1], dim=-2) < 0  # (..., T - 1)
    first = torch.ones_like(flips[..., :1], dtype=q.dtype)
    signs = torch.cat([first, torch.cumprod(1.0 - 2.0 * flips.to(q.dtype), -1)], dim=-1)
    return q * signs[..., None, :]


def phase_steps(phase: Tensor, wrap_min: float) -> Tensor:
    """``(..., T - 1)`` frame-to-frame phase change; a drop of at least ``wrap_min`` is a wrap
    (the checker's rule)."""
    steps = torch.diff(phase, dim=-1)
    return torch.where(steps <= -wrap_min, steps + 1.0, steps)


def monotone_steps(phase: Tensor, wrap_min: float) -> Tensor:
    """``(..., T)`` forward steps (the first 0): every backward step held (running maximum),
    each step capped just below ``1 - wrap_min`` (a longer one would wrap into a drop that the
    checker reads as backward)."""
    steps = torch.cat([torch.zeros_like(phase[..., :1]), phase_steps(phase, wrap_min)], dim=-1)
    held = torch.cummax(torch.cumsum(steps, -1), dim=-1).values
    cap = (1.0 - wrap_min) * PHASE_STEP_CAP
    return torch.diff(held, dim=-1, prepend=held[..., :1]).clamp_max(cap)


def wrap_phase(start: Tensor, steps: Tensor) -> Tensor:
    """``start (..., 1) + cumsum(steps)`` wrapped into [0, 1)."""
    wrapped = torch.remainder(start + torch.cumsum(steps, -1), 1.0)
    return torch.where(wrapped >= 1.0, wrapped - 1.0, wrapped)  # remainder(-tiny) == 1.0


def monotone_phase(phase: Tensor, wrap_min: float) -> Tensor:
    """``(..., T)`` phase unwrapped, backward steps held, wrapped into [0, 1) again."""
    return wrap_phase(phase[..., :1], monotone_steps(phase, wrap_min))


def steps_at_rate(steps: Tensor, low: float, high: float, cap: float) -> Tensor:
    """``(..., T)`` monotone steps (first 0) whose least-squares phase slope (cycles per frame)
    lies in ``[low, high]``: a slope above is scaled down (steps stay >= 0), one below gets a
    constant added to every step (a ramp adds its slope exactly); inside, steps are kept."""
    frames = steps.shape[-1]
    t = torch.arange(frames, dtype=steps.dtype, device=steps.device)
    tc = t - t.mean()
    u = torch.cumsum(steps, -1)
    slope = ((u - u.mean(-1, keepdim=True)) * tc).sum(-1, keepdim=True) / (tc * tc).sum()
    scale = torch.where(slope > high, high / slope.clamp_min(1e-30), torch.ones_like(slope))
    ramp = torch.where(slope < low, low - slope, torch.zeros_like(slope))
    moved = (steps * scale + ramp * (t > 0).to(steps.dtype)).clamp_max(cap)
    inside = (slope >= low) & (slope <= high)
    return torch.where(inside, steps, moved)


def quaternion_rate(q: Tensor, fps: float) -> Tensor:
    """World angular velocity ``2 vec(D[q] conj(q))`` of unit ``(..., 4, T)`` -> ``(..., 3, T)``."""
    dq = time_derivative(q, fps, axis=-1)
    w, v = q[..., :1, :], q[..., 1:, :]
    dw, dv = dq[..., :1, :], dq[..., 1:, :]
    return 2.0 * (w * dv - dw * v - torch.linalg.cross(dv, v, dim=-2))


def curvature(velocity: Tensor, acceleration: Tensor, bound: float) -> Tensor:
    """``a_perp / (|v|^2 + floor^2)`` of ``(..., 3, T)``, magnitude held within ``bound``."""
    speed2 = torch.sum(velocity * velocity, dim=-2, keepdim=True)
    along = torch.sum(acceleration * velocity, dim=-2, keepdim=True) / speed2.clamp_min(1e-12)
    value = (acceleration - along * velocity) / (speed2 + CURVATURE_SPEED_FLOOR**2)
    norm = torch.linalg.vector_norm(value, dim=-2, keepdim=True)
    return value * (bound / norm.clamp_min(bound)).clamp_max(1.0)


class ContractProjection:
    """The latent contract's projection of ``(B, 25, T)`` motion (see the module docstring).

    ``motion_mean``/``motion_std`` ``(25,)`` are the normaliser's: the std is the metric of the
    coherent triple (normalised units), and :meth:`normalised` wraps the projection for the
    sampler's normalised x0 estimates. Linear maps are built once per (frames, fps, device).
    """

    def __init__(self, sanity: SanityConfig, motion_mean, motion_std) -> None:
        self.sanity = sanity
        self.mean = np.asarray(motion_mean, np.float64).reshape(-1)
        self.std = np.asarray(motion_std, np.float64).reshape(-1)
        if not self.mean.shape == self.std.shape == (MotionDim.CHANNELS,):
            raise ShapeError(
                "the projection needs one mean and std per motion channel",
                expected=(MotionDim.CHANNELS,),
                found=(self.mean.shape, self.std.shape),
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

    def physical(self, x: Tensor, fps: float, tempo: float | None = None) -> Tensor:
        """Projected copy of physical ``(B, 25, T)`` motion at ``fps`` (tempo in bpm or None)."""
        if x.ndim != 3 or x.shape[1] != MotionDim.CHANNELS or x.shape[2] < 4:
            raise ShapeError(
                "the contract projection expects (B, 25, T >= 4) motion",
                expected="(B, 25, T)",
                found=tuple(x.shape),
            )
        cfg = self.sanity
        out = x.clone()
        quat = unit_quaternions(x[:, MotionDim.QUATERNION])
        out[:, MotionDim.QUATERNION] = quat
        out[:, MotionDim.ANGULAR_VELOCITY] = quaternion_rate(quat, fps)
        position = self.positions(x, fps)  # (B, 3, F)
        velocity = time_derivative(position, fps, axis=-1)
        acceleration = time_derivative(velocity, fps, axis=-1)
        for group, value in zip(_TRIPLE, (position, velocity, acceleration), strict=True):
            out[:, group] = value
        bound = cfg.curvature_max * (1.0 - CURVATURE_MARGIN)
        out[:, MotionDim.CURVATURE] = curvature(velocity, acceleration, bound)
        out[:, MotionDim.TENSION] = x[:, MotionDim.TENSION].clamp(0.0, 1.0)
        out[:, MotionDim.MOMENTUM] = x[:, MotionDim.MOMENTUM].clamp_min(0.0)
        out[:, MotionDim.STABILITY] = x[:, MotionDim.STABILITY].clamp(0.0, 1.0)
        out[:, MotionDim.PHASE] = self.phase(x[:, MotionDim.PHASE], fps, tempo)
        return out

    def positions(self, x: Tensor, fps: float) -> Tensor:
        """The coherent positions ``(B, 3, T)`` of physical ``x (B, 25, T)``: a dense map
        product up to :data:`DENSE_MAX_FRAMES` frames (a phrase in the sampling loop), the
        sparse solve beyond (a stitched song: the dense map of 1844 frames took 2.5 s)."""
        frames = x.shape[2]
        if frames > DENSE_MAX_FRAMES:
            solve = CoherentProjection(frames, fps, self.scale)
            solved = [
                solve(*(x[b, g].T.double().cpu().numpy() for g in _TRIPLE))[0].T
                for b in range(x.shape[0])
            ]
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
        return wrap_phase(phase[..., :1], steps)

    def normalised(self, frames: int, fps: float, tempo: float | None = None) -> Clip:
        """The in-loop projection of normalised x0 estimates ``(B, 25, frames)`` at ``fps``."""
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
                    torch.as_tensor(v).to(x0.device, x0.dtype)[:, None]
                    for v in (self.mean, self.std)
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
