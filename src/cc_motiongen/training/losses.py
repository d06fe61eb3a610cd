"""Structure-aware loss terms on the model's clean-motion estimate (docs/training.md).

The diffusion loss is a plain MSE; these optional terms, each weighted in ``TrainingConfig``
(``loss_velocity``, ``loss_acceleration``, ``loss_quat_norm``, ``loss_phase_range``; all off by
default), push the estimate ``x0`` towards the latent contract (``contract.py``):

* velocity equals the central difference of position (seconds, one-sided at the ends),
* acceleration equals the central difference of velocity,
* the orientation quaternion has unit norm,
* the phase lies inside [0, 1].

``x0`` arrives normalised; it is de-normalised with the training :class:`Normalizer` first. The
two derivative residuals are then divided by the channel's standard deviation, so they are in
the same units as the diffusion MSE and a weight of about 1 is meaningful whatever the scale of
the data. Layout is channel-first ``(B, 25, T)`` throughout.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F

from cc_motiongen.config import TrainingConfig
from cc_motiongen.contract import time_derivative
from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim

Fps = float | torch.Tensor  # a scalar, or (B,) per sample


def _rate(fps: Fps, x: torch.Tensor) -> torch.Tensor:
    """``fps`` as ``(B, 1, 1)`` (or ``(1, 1, 1)``), to broadcast over ``x``'s ``(B, C, T)``."""
    return torch.as_tensor(fps, dtype=x.dtype, device=x.device).reshape(-1, 1, 1)


def _scaled_mse(residual: torch.Tensor, std: torch.Tensor | None) -> torch.Tensor:
    if std is not None:
        residual = residual / std.reshape(1, -1, 1)
    return residual.square().mean()


def velocity_term(motion: torch.Tensor, fps: Fps, std: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared gap between velocity and the derivative of position (per channel std)."""
    derivative = time_derivative(motion[:, MotionDim.POSITION], _rate(fps, motion), axis=-1)
    residual = motion[:, MotionDim.VELOCITY] - derivative
    return _scaled_mse(residual, None if std is None else std[MotionDim.VELOCITY])


def acceleration_term(
    motion: torch.Tensor, fps: Fps, std: torch.Tensor | None = None
) -> torch.Tensor:
    """Mean squared gap between acceleration and the derivative of velocity."""
    derivative = time_derivative(motion[:, MotionDim.VELOCITY], _rate(fps, motion), axis=-1)
    residual = motion[:, MotionDim.ACCELERATION] - derivative
    return _scaled_mse(residual, None if std is None else std[MotionDim.ACCELERATION])


def quat_norm_term(motion: torch.Tensor, fps: Fps, std: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared deviation of the quaternion norm from 1."""
    norm = torch.linalg.vector_norm(motion[:, MotionDim.QUATERNION], dim=1)
    return (norm - 1.0).square().mean()


def phase_range_term(
    motion: torch.Tensor, fps: Fps, std: torch.Tensor | None = None
) -> torch.Tensor:
    """Mean squared distance of the phase outside [0, 1]."""
    phase = motion[:, MotionDim.PHASE]
    return (F.relu(-phase).square() + F.relu(phase - 1.0).square()).mean()


TERMS: dict[str, Callable[..., torch.Tensor]] = {
    "velocity": velocity_term,
    "acceleration": acceleration_term,
    "quat_norm": quat_norm_term,
    "phase_range": phase_range_term,
}


@dataclass(frozen=True)
class StructureWeights:
    """Weight of each structure term; 0 switches a term off (not even computed)."""

    velocity: float = 0.0
    acceleration: float = 0.0
    quat_norm: float = 0.0
    phase_range: float = 0.0

    @classmethod
    def from_config(cls, config: TrainingConfig) -> StructureWeights:
        return cls(
            velocity=config.loss_velocity,
            acceleration=config.loss_acceleration,
            quat_norm=config.loss_quat_norm,
            phase_range=config.loss_phase_range,
        )

    def active(self) -> dict[str, float]:
        return {name: w for name, w in vars(self).items() if w > 0}

    @property
    def enabled(self) -> bool:
        return bool(self.active())


class StructureLoss(NamedTuple):
    """The weighted sum and each enabled term unweighted (for logging)."""

    total: torch.Tensor
    terms: dict[str, torch.Tensor]


def structure_terms(
    motion: torch.Tensor, fps: Fps, std: torch.Tensor | None = None, names: Any = TERMS
) -> dict[str, torch.Tensor]:
    """Unweighted terms on physical ``(B, 25, T)`` motion (``std``: (25,) residual scale)."""
    if motion.ndim != 3 or motion.shape[1] != MotionDim.CHANNELS:
        raise ShapeError(
            "structure terms take channel-first motion", expected="(B, 25, T)", found=motion.shape
        )
    return {name: TERMS[name](motion, fps, std) for name in names}


def structure_loss(
    x0_pred: torch.Tensor, normalizer: Any, fps: Fps, weights: StructureWeights
) -> StructureLoss:
    """Weighted structure terms on a normalised x0 estimate (de-normalised here)."""
    active = weights.active()
    if not active:
        return StructureLoss(x0_pred.new_zeros(()), {})
    physical = normalizer.denormalize_motion(x0_pred.float())
    std = torch.as_tensor(normalizer.motion_std, dtype=physical.dtype, device=physical.device)
    terms = structure_terms(physical, fps, std, names=active)
    total = sum((active[name] * value for name, value in terms.items()), x0_pred.new_zeros(()))
    return StructureLoss(total, terms)
