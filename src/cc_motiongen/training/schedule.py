"""Optimisation pieces of the training loop: LR schedule, run length, AMP, EMA.

The schedule is linear warmup then cosine decay, counted in optimizer steps (so gradient
accumulation does not stretch the warmup; it ends at the configured optimizer step). The EMA
is a frozen copy of the model updated with one fused ``lerp`` per step.
"""

from __future__ import annotations

import copy
import math

import torch

from cc_motiongen.config import Settings
from cc_motiongen.device import resolve_precision


def lr_factor(step: int, warmup_steps: int, total_steps: int) -> float:
    """Multiplier of the peak lr for optimizer step ``step + 1`` (0-based ``step``).

    Linear warmup reaches the peak at optimizer step ``warmup_steps``, then cosine decay to 0
    at ``total_steps``. Counted in optimizer steps, so accumulation does not stretch warmup.
    """
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return 0.5 * (1.0 + math.cos(math.pi * progress))


def planned_steps(settings: Settings, samples_per_epoch: int) -> int:
    """Optimizer steps of the run: run.max_steps or run.epochs, whichever ends first.

    Batches run on across epoch ends, so ``epochs`` is ``epochs * samples_per_epoch`` samples.
    """
    run, cfg = settings.run, settings.training
    if run.epochs is None:
        return run.max_steps
    batches = math.ceil(run.epochs * samples_per_epoch / cfg.batch_size)
    return min(run.max_steps, math.ceil(batches / cfg.grad_accum))


def amp_dtype(precision: str, device: str) -> torch.dtype | None:
    """Autocast dtype for ``training.precision`` on a device type (None: full precision)."""
    dtype = resolve_precision(precision, device, "training.precision")
    return None if dtype == torch.float32 else dtype


class EMA:
    """Exponential moving average of the weights: a frozen copy updated in place."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = decay
        self.module = copy.deepcopy(model).eval().requires_grad_(False)
        self._pairs = list(zip(self.module.parameters(), model.parameters(), strict=True))
        self._buffers = list(zip(self.module.buffers(), model.buffers(), strict=True))

    @torch.no_grad()
    def update(self) -> None:
        """``ema += (1 - decay) * (weights - ema)``, one fused call for all parameters."""
        ema: list[torch.Tensor] = [e for e, _ in self._pairs]
        live: list[torch.Tensor] = [p.detach() for _, p in self._pairs]
        torch._foreach_lerp_(ema, live, 1.0 - self.decay)
        for ema_b, b in self._buffers:
            ema_b.copy_(b)
