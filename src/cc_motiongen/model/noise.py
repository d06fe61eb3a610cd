"""Randomness as an argument: one ``torch.Generator`` per candidate, so candidate k
is the same drawn alone or among N.

:class:`CandidateNoise` draws every Gaussian the sampler needs (x_T, the eta noise of each step,
the noised known frames of inpainting) block by block, candidate k from generator k only, so a
candidate is reproducible alone and its seed can be logged beside its scores.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from cc_motiongen.errors import ShapeError


class CandidateNoise:
    """Gaussian draws for N candidates, candidate k from its own generator only.

    Each candidate's ``(1, C, T)`` block is drawn on its generator's device and moved to the
    sampling device, so candidate k's noise is the same alone or among N, and the same on CPU
    and GPU when the generators are CPU generators.
    """

    def __init__(
        self, generators: list[torch.Generator], shape: tuple[int, ...], device: torch.device | str
    ) -> None:
        self.generators = generators
        self.shape = (1, *shape)
        self.device = torch.device(device)

    def draw(self) -> Tensor:
        """``(N, C, T)`` standard normal, block k from generator k."""
        parts = [torch.randn(self.shape, generator=g, device=g.device) for g in self.generators]
        return torch.cat(parts).to(self.device)


def check_sample_shape(shape: Sequence[int], generators: list[torch.Generator]) -> int:
    """The candidate count N of a sample shape ``(N, C, T)``, which needs N generators."""
    if len(shape) != 3:
        raise ShapeError("sample shape must be (N, C, T)", expected="(N, C, T)", found=shape)
    if len(generators) != shape[0]:
        raise ShapeError(
            "one torch.Generator per candidate", expected=shape[0], found=len(generators)
        )
    return int(shape[0])
