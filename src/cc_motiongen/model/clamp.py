"""The physical x0 clamp of the sampler: one concept, built in one place.

At every reverse step the x0 estimate is clamped to what the sanity checker accepts, in physical
units: :func:`sanity_bounds` gives the per-channel bounds, :class:`PhysicalClip` applies them to
normalised estimates, and :func:`x0_clamp` builds the clamp a sampler uses from the ``diffusion``
section (``clip_x0``, ``clip_value``), the ``sanity`` section and the model's normaliser.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from cc_motiongen.config import DiffusionConfig, SanityConfig
from cc_motiongen.errors import ConfigError, ShapeError
from cc_motiongen.types import MotionDim

if TYPE_CHECKING:  # only an annotation: the clamp reads the normaliser's two arrays
    from cc_motiongen.data.normalize import Normalizer

Clip = Callable[[Tensor], Tensor]  # normalised x0 (B, C, T) -> clamped x0 (B, C, T)
CLIP_MARGIN = 1e-4  # relative: the x0 clamp sits this far inside the sanity bounds


def x0_clamp(
    diffusion: DiffusionConfig, sanity: SanityConfig, normalizer: Normalizer
) -> PhysicalClip | None:
    """The sampler's x0 clamp, or None when ``diffusion.clip_x0`` is off.

    Every channel is bounded by ``diffusion.clip_value`` (unset: ``sanity.max_abs``), quaternion
    and phase channels by their sanity ranges (:func:`sanity_bounds`); the bounds are pulled in
    by ``CLIP_MARGIN`` so that a value clamped to a bound still passes the checker after the
    float32 round trip through the normaliser.
    """
    if not diffusion.clip_x0:
        return None
    clip_value = diffusion.clip_value
    if clip_value is not None and clip_value > sanity.max_abs:
        raise ConfigError(
            "the x0 clamp must lie inside the sanity bound",
            key="diffusion.clip_value",
            expected=f"<= sanity.max_abs ({sanity.max_abs})",
            found=clip_value,
        )
    low, high = sanity_bounds(sanity, clip_value)
    low, high = low * (1 - CLIP_MARGIN), high * (1 - CLIP_MARGIN)
    return PhysicalClip(normalizer.motion_mean, normalizer.motion_std, low, high)


def sanity_bounds(
    sanity: SanityConfig, max_abs: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Physical per-channel bounds ``(low (25,), high (25,))`` of the sanity checker.

    Every channel is within ``max_abs`` (default ``sanity.max_abs``; :func:`x0_clamp` passes
    ``diffusion.clip_value`` for a tighter clamp); quaternion components within
    ``1 + quat_norm_tol`` (a unit quaternion's components lie in [-1, 1]); phase within
    ``[-phase_tol, 1 + phase_tol]``.
    """
    bound = sanity.max_abs if max_abs is None else float(max_abs)
    high = np.full(MotionDim.CHANNELS, bound, dtype=np.float32)
    low = -high
    quat = min(bound, 1.0 + sanity.quat_norm_tol)
    low[MotionDim.QUATERNION], high[MotionDim.QUATERNION] = -quat, quat
    low[MotionDim.PHASE] = max(-bound, -sanity.phase_tol)
    high[MotionDim.PHASE] = min(bound, 1.0 + sanity.phase_tol)
    return low, high


class PhysicalClip:
    """x0 clipping in physical units for normalised ``(B, 25, T)`` estimates.

    The estimate is de-normalised with the data's statistics, clamped per channel to
    ``[low, high]`` and normalised again. Because normalisation is affine and increasing per
    channel, that equals one clamp in normalised units at ``(low - mean) / std`` and
    ``(high - mean) / std``, which is how it is computed (and values inside stay bit-exact).
    """

    def __init__(self, motion_mean, motion_std, low, high) -> None:
        mean, std = _channel_vector(motion_mean), _channel_vector(motion_std)
        low, high = _channel_vector(low), _channel_vector(high)
        if not mean.shape == std.shape == low.shape == high.shape:
            raise ShapeError(
                "PhysicalClip needs one mean, std, low and high per channel",
                found=[tuple(v.shape) for v in (mean, std, low, high)],
            )
        if not torch.all(low < high):
            raise ConfigError(
                "clip bounds must have low < high on every channel",
                found=(low.tolist(), high.tolist()),
            )
        std = std.clamp(min=torch.finfo(torch.float32).tiny)
        self.low_norm = ((low - mean) / std).float()  # (C,)
        self.high_norm = ((high - mean) / std).float()
        self._cache: dict[tuple[torch.device, torch.dtype], tuple[Tensor, Tensor]] = {}

    def __call__(self, x0: Tensor) -> Tensor:
        if x0.ndim != 3 or x0.shape[1] != self.low_norm.shape[0]:
            raise ShapeError(
                "PhysicalClip expects (B, C, T) normalised motion",
                expected=f"(B, {self.low_norm.shape[0]}, T)",
                found=tuple(x0.shape),
            )
        key = (x0.device, x0.dtype)
        if key not in self._cache:
            self._cache[key] = (
                self.low_norm.to(x0.device, x0.dtype)[:, None],
                self.high_norm.to(x0.device, x0.dtype)[:, None],
            )
        low, high = self._cache[key]
        return torch.clamp(x0, low, high)


def _channel_vector(x) -> Tensor:
    vec = torch.as_tensor(np.asarray(x, dtype=np.float64) if not torch.is_tensor(x) else x)
    return vec.to(torch.float64).reshape(-1)
