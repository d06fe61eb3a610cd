"""Running sums of a training run: a step's accumulation window of micro-batches, the step's
totals over the ranks, and the steps between two log lines (tensors are read only when logged).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import torch


class MicroBatch(NamedTuple):
    """What one micro-batch's forward and backward leave for the step."""

    loss: torch.Tensor  # () detached
    terms: dict[str, torch.Tensor]  # structure-loss terms, detached
    samples: int
    dropped: int  # conditions zeroed by conditioning dropout


@dataclass
class Window:
    """The micro-batches of one optimizer step's accumulation window, summed."""

    micro: int = 0
    loss: torch.Tensor | None = None
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    samples: int = 0
    dropped: int = 0

    def add(self, part: MicroBatch) -> None:
        self.loss = part.loss if self.loss is None else self.loss + part.loss
        for name, value in part.terms.items():
            self.terms[name] = self.terms[name] + value if name in self.terms else value
        self.micro += 1
        self.samples += part.samples
        self.dropped += part.dropped

    def mean_terms(self) -> dict[str, torch.Tensor]:
        return {name: value / self.micro for name, value in self.terms.items()}


class StepTotals(NamedTuple):
    """An optimizer step over every rank: mean loss, samples and dropped conditions."""

    loss: float
    samples: int
    dropped: int


@dataclass
class Meter:
    """Running sums of the optimizer steps since the last log line."""

    loss: float = 0.0
    steps: int = 0
    samples: int = 0
    dropped: int = 0
    grad_norm: torch.Tensor | None = None  # of the last step
    terms: dict[str, torch.Tensor] = field(default_factory=dict)  # structure-loss terms
    started: float = field(default_factory=time.perf_counter)

    def add(self, totals: StepTotals, grad_norm: torch.Tensor, window: Window) -> None:
        """One optimizer step: its totals, gradient norm and the window's mean terms."""
        self.loss += totals.loss
        self.steps += 1
        self.samples += totals.samples
        self.dropped += totals.dropped
        self.grad_norm = grad_norm
        for name, value in window.mean_terms().items():
            self.terms[name] = self.terms[name] + value if name in self.terms else value
