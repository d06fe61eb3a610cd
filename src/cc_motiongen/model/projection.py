"""The one projection onto the latent contract, in the sampling loop and in refinement.

The x0 clamp (``clamp.py``) bounds every channel; :class:`ContractProjection` goes
further and moves motion onto the latent contract (its formulas: :mod:`cc_motiongen.contract`),
batched over candidates, on the motion's device, channel-first ``(B, 25, T)``. The sampler
applies it to every step's x0 estimate (:meth:`ContractProjection.normalised`) and to the
drawn motion; refinement (``inference/proximal.py``) to its anchor and to its result:

* quaternions: the nearest path coherent with the stated angular velocity (the pair (q, D[q])
  in the same weighted least squares as the position), normalised and sign-continuous
  (consecutive dot products >= 0);
* position, velocity, acceleration replaced by the nearest coherent triple in the std-weighted
  least squares of :class:`CoherentPath` (the same solver refinement uses; here its
  factorisation is applied as one dense linear map per axis, one ``bmm`` per candidate so that a
  candidate's rounding does not depend on its batch), or with ``keep_path`` (refinement after
  its gradient steps) the stated position and quaternion kept and their derivatives rebuilt;
  velocity and acceleration are then exactly ``time_derivative`` of position and velocity;
* angular velocity ``2 vec(D[q] conj(q))`` of the projected quaternion, curvature
  ``a_perp / (|v|^2 + 1)`` of the projected derivatives (``data/latents.py``), its magnitude
  held within ``sanity.curvature_max``;
* tension and stability clamped into [0, 1], momentum to >= 0;
* phase unwrapped, every backward step held, and with a tempo its least-squares rate pulled into
  ``tempo / 60 * (1 +- PHASE_RATE_TARGET * phase_rate_tol)``, then wrapped into [0, 1). Given
  the music's beats (seconds from the first frame), the phase projected is the music's own beat
  phase (``data.latents.phase_from_beats``: 0 on each beat, linear between), held to the same
  rate, in place of the estimate's: the contract defines the channel as the beat phase, and the
  decoder times the body's speed dips by its wraps (docs/inputs.md, "The beat in motion").

The projection is idempotent up to float rounding and leaves ground truth unchanged up to it
(tests/model/test_projection.py). What it cannot give (jerk, rotation step size, ``max_abs`` of a
derivative of a jerky position) remains the model's to pass (docs/inference.md).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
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
from cc_motiongen.data.latents import phase_from_beats
from cc_motiongen.errors import ShapeError
from cc_motiongen.model.clamp import Clip
from cc_motiongen.types import MotionDim

SCALE_FLOOR = 1e-3  # smallest channel scale, so a constant channel is not blown up
PHASE_STEP_CAP = 0.999  # of the longest forward phase step that cannot read as backward
PHASE_RATE_TARGET = 0.5  # pull the phase rate within this fraction of sanity.phase_rate_tol
CURVATURE_MARGIN = 1e-3  # relative: held curvature sits this far inside the sanity bound
MAP_CACHE = 8  # (frames, fps, device, dtype) linear maps kept
DENSE_MAX_FRAMES = 512  # longer motions (a whole song) use the sparse factorisation, O(frames)
_TRIPLE = (MotionDim.POSITION, MotionDim.VELOCITY, MotionDim.ACCELERATION)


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


class CoherentPath:
    """The nearest coherent path of ``k`` components and its first derivatives in a scaled
    metric.

    Given stated values ``x_0`` and stated derivatives ``x_1`` (and ``x_2``), per component
    ``x = argmin sum_j |D^j x - x_j|^2 / s_j^2`` (``D`` the contract's derivative), then
    ``D^j x``: a weighted least-squares (Euclidean) projection onto the paths whose stated
    derivatives are their derivatives, so a coherent path is its own projection and every
    stated order counts by its own scale. With the data's std as scales (the model's normalised
    units) this is the maximum-likelihood coherent path under equal normalised errors. The
    normal equations are sparse and banded; they are factorised once per (frames, fps, scales).
    """

    def __init__(self, frames: int, fps: float, scales: Sequence[np.ndarray]) -> None:
        if len(scales) < 2:
            raise ShapeError("a coherent path needs a value and a derivative", found=len(scales))
        d = derivative_operator(frames, fps)
        self.ops = [sparse.identity(frames, format="csr"), d]
        for _ in range(len(scales) - 2):
            self.ops.append((d @ self.ops[-1]).tocsr())
        s0 = np.asarray(scales[0], np.float64)
        self.weights = [np.ones_like(s0)] + [
            (s0 / np.asarray(s, np.float64)) ** 2 for s in scales[1:]
        ]
        grams = [(op.T @ op).tocsc() for op in self.ops]
        self.solvers = [
            splu(sum(w[i] * g for w, g in zip(self.weights, grams, strict=True)).tocsc()).solve
            for i in range(s0.size)
        ]

    def __call__(self, *stated: np.ndarray) -> tuple[np.ndarray, ...]:
        """The coherent value and derivatives, each ``(F, k)``, nearest to the stated ones."""
        rhs = sum(w * (op.T @ x) for w, op, x in zip(self.weights, self.ops, stated, strict=True))
        value = np.stack([solve(rhs[:, i]) for i, solve in enumerate(self.solvers)], axis=1)
        return tuple(op @ value for op in self.ops)

    def value_map(self) -> np.ndarray:
        """``(k, nF, F)`` float64 for ``n`` stated orders: per component ``i``, the stated
        orders stacked along time, ``[x_0 | x_1 | ...] @ map[i]``, are the projected value:
        the factorisation applied to the identity."""
        maps = []
        for i, solve in enumerate(self.solvers):  # x = A^-1 sum_j w_j (D^j)^T x_j
            blocks = [
                w[i] * solve(op.T.toarray()) for w, op in zip(self.weights, self.ops, strict=True)
            ]
            maps.append(np.concatenate([b.T for b in blocks], axis=0))
        return np.stack(maps)


def quaternion_derivative(q: Tensor, omega: Tensor, dot: Tensor) -> Tensor:
    """``D[q] = (dot, omega / 2) q`` of unit ``q (..., 4, T)``: the derivative whose world
    angular velocity ``2 vec(D[q] conj(q))`` is ``omega (..., 3, T)`` and whose part along
    ``q`` is ``dot (..., 1, T)`` (:func:`cc_motiongen.contract.angular_velocity` inverted)."""
    w, v, u = q[..., :1, :], q[..., 1:, :], 0.5 * omega
    scalar = dot * w - torch.sum(u * v, dim=-2, keepdim=True)
    vector = dot * v + w * u + torch.linalg.cross(u, v, dim=-2)
    return torch.cat([scalar, vector], dim=-2)


# ---------------------------------------------------------------- beats, phase steps and bounds


Beats = tuple[np.ndarray, ...]  # per row (or one for all rows): beat times, s from frame 0


def beat_phase_rows(beats: Beats, rows: int, frames: int, fps: float) -> np.ndarray:
    """``(rows, frames)`` music beat phase at frame times ``arange(frames) / fps``, NaN on a
    row whose beats are fewer than two (no beat phase is defined there: it keeps its own).
    ``beats`` holds one array for every row or one per row."""
    if len(beats) not in (1, rows):
        raise ShapeError(
            "beat times must be given once or once per row",
            key="beats",
            expected=f"1 or {rows} arrays",
            found=len(beats),
        )
    times = np.arange(frames, dtype=np.float64) / fps
    out = np.full((len(beats), frames), np.nan)
    for i, row in enumerate(beats):
        row = np.asarray(row, np.float64).reshape(-1)
        if row.size >= 2:
            out[i] = phase_from_beats(times, row)
    return out if len(beats) == rows else np.repeat(out, rows, axis=0)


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
    coherent paths (normalised units), and :meth:`normalised` wraps the projection for the
    sampler's normalised x0 estimates. Refinement, which works in physical units alone, passes
    its own metric as ``motion_std`` and None as the mean. Linear maps are built once per
    (path, frames, fps, device, dtype).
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
        # The orientation's orders: the quaternion and its derivative, whose scale is half the
        # angular velocity's (|D[q]| = |omega| / 2 for a unit q), the same for its 4 components.
        rate = 0.5 * float(np.sqrt(np.mean(self.scale[MotionDim.ANGULAR_VELOCITY] ** 2)))
        self.path_scales = {
            "position": [self.scale[g] for g in _TRIPLE],
            "orientation": [self.scale[MotionDim.QUATERNION], np.full(4, rate)],
        }
        self._maps: dict[tuple, Tensor] = {}

    def path_map(self, path: str, frames: int, fps: float, like: Tensor) -> Tensor:
        """``(k, nF, F)`` map of :meth:`CoherentPath.value_map` of ``path`` (position:
        ``(3, 3F, F)``, orientation: ``(4, 2F, F)``) on ``like``'s device."""
        key = (path, frames, float(fps), like.device, like.dtype)
        if key not in self._maps:
            if len(self._maps) >= MAP_CACHE:
                self._maps.clear()
            maps = CoherentPath(frames, fps, self.path_scales[path]).value_map()
            self._maps[key] = torch.as_tensor(maps).to(like.device, like.dtype)
        return self._maps[key]

    def physical(
        self,
        x: Tensor,
        fps: float,
        tempo: float | None = None,
        beats: Beats | None = None,
        keep_path: bool = False,
    ) -> Tensor:
        """Projected copy of physical ``(B, 25, T)`` motion at ``fps`` (tempo in bpm or None;
        ``beats``: the music's beat times, once or per row, whose phase the phase channel takes).
        ``keep_path``: the stated position and (unit, sign-continuous) quaternion are kept and
        their derivatives rebuilt from them (what refinement needs after its gradient moved
        them), instead of the nearest coherent paths."""
        if x.ndim != 3 or x.shape[1] != MotionDim.CHANNELS or x.shape[2] < 4:
            raise ShapeError(
                "the contract projection expects (B, 25, T >= 4) motion",
                expected="(B, 25, T)",
                found=tuple(x.shape),
            )
        cfg = self.sanity
        out = x.clone()
        if keep_path:
            quat = unit_quaternions(x[:, MotionDim.QUATERNION], axis=-1)
            position = x[:, MotionDim.POSITION]
        else:
            quat = self.orientations(x, fps)  # (B, 4, F)
            position = self.coherent("position", [x[:, g] for g in _TRIPLE], fps)  # (B, 3, F)
        out[:, MotionDim.QUATERNION] = quat
        out[:, MotionDim.ANGULAR_VELOCITY] = angular_velocity(quat, fps, axis=-1)
        velocity = time_derivative(position, fps, axis=-1)
        acceleration = time_derivative(velocity, fps, axis=-1)
        for group, value in zip(_TRIPLE, (position, velocity, acceleration), strict=True):
            out[:, group] = value
        bound = cfg.curvature_max * (1.0 - CURVATURE_MARGIN)
        out[:, MotionDim.CURVATURE] = held_norm(curvature(velocity, acceleration, axis=-1), bound)
        for channel, (low, high) in RANGES.items():
            out[:, channel] = x[:, channel].clamp(low, high)
        phase = x[:, MotionDim.PHASE]
        if beats is not None:
            music = torch.as_tensor(beat_phase_rows(beats, x.shape[0], x.shape[2], fps))
            music = music.to(x.device, x.dtype)
            phase = torch.where(torch.isnan(music), phase, music)
        out[:, MotionDim.PHASE] = self.phase(phase, fps, tempo)
        return out

    def orientations(self, x: Tensor, fps: float) -> Tensor:
        """Unit sign-continuous quaternions ``(B, 4, T)`` of physical ``x (B, 25, T)``, the
        nearest coherent with its stated angular velocity: the stated derivative is
        :func:`quaternion_derivative` of the stated (unit) quaternion, its angular velocity
        channel and its own part along ``q``, so a coherent motion keeps its quaternion."""
        quat = unit_quaternions(x[:, MotionDim.QUATERNION], axis=-1)
        dot = torch.sum(time_derivative(quat, fps, axis=-1) * quat, dim=-2, keepdim=True)
        rate = quaternion_derivative(quat, x[:, MotionDim.ANGULAR_VELOCITY], dot)
        return unit_quaternions(self.coherent("orientation", [quat, rate], fps), axis=-1)

    def coherent(self, path: str, stated: list[Tensor], fps: float) -> Tensor:
        """The coherent value ``(B, k, T)`` of ``path`` nearest to its ``stated`` orders (each
        ``(B, k, T)``, physical): a dense map product up to :data:`DENSE_MAX_FRAMES` frames (a
        phrase in the sampling loop), the sparse solve beyond (a stitched song: the dense map
        of 1844 frames took 2.5 s)."""
        like = stated[0]
        frames = like.shape[2]
        if frames > DENSE_MAX_FRAMES:
            solve = CoherentPath(frames, fps, self.path_scales[path])
            solved = [
                solve(*(order[b].T.double().cpu().numpy() for order in stated))[0].T
                for b in range(like.shape[0])
            ]
            return torch.as_tensor(np.stack(solved)).to(like.device, like.dtype)
        joined = torch.cat(stated, dim=-1)  # (B, k, nF)
        maps = self.path_map(path, frames, fps, like)  # (k, nF, F)
        # One product per candidate, not one for the batch: a GEMM's rounding depends on its
        # row count, and candidate k must not change with the candidates drawn beside it.
        rows = [torch.bmm(joined[b : b + 1].transpose(0, 1), maps) for b in range(like.shape[0])]
        return torch.cat(rows, dim=1).transpose(0, 1)

    def time_major(
        self, motion: np.ndarray, fps: float, tempo: float | None, beats: Beats | None = None
    ) -> np.ndarray:
        """:meth:`physical` of time-major ``(n, F, 25)`` NumPy motion, float32 out."""
        x = torch.as_tensor(np.ascontiguousarray(np.swapaxes(motion, 1, 2)))
        with torch.no_grad():
            out = self.physical(x, fps, tempo, beats).numpy()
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

    def normalised(
        self, frames: int, fps: float, tempo: float | None = None, beats: Beats | None = None
    ) -> Clip:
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
                return (self.physical(x0 * std + mean, fps, tempo, beats) - mean) / std

        return project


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
