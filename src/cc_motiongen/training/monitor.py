"""What a training run reports: TensorBoard scalars and the progress bar.

:class:`Monitor` writes the means of a :class:`~cc_motiongen.training.tally.Meter` to
``RUN/tensorboard`` and the tqdm bar. Only rank 0 monitors: on the other ranks the monitor is
silent and writes nothing.
"""

from __future__ import annotations

import time
from pathlib import Path
from types import TracebackType

from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from cc_motiongen.training.tally import Meter

TENSORBOARD_DIR = "tensorboard"


class Monitor:
    """TensorBoard scalars and the progress bar of one ``fit``, at the current optimizer step."""

    def __init__(self, run_dir: Path, *, step: int, total_steps: int, enabled: bool) -> None:
        self.step = step
        # TensorBoard hides the events a killed run wrote after the step we continue from
        # (all of them for a fresh start: such a run never reached a checkpoint).
        purge = step + 1 if step else 0
        self.writer = (
            SummaryWriter(str(run_dir / TENSORBOARD_DIR), purge_step=purge) if enabled else None
        )
        self.bar = tqdm(
            total=total_steps,
            initial=step,
            unit="step",
            desc="train",
            disable=None if enabled else True,  # None: off when not on a terminal
            dynamic_ncols=True,
        )

    def __enter__(self) -> Monitor:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.bar.close()
        if self.writer is not None:
            self.writer.close()

    def advance(self, step: int) -> None:
        """The loop reached optimizer step ``step``."""
        self.step = step
        self.bar.update(1)

    def scalar(self, tag: str, value: float) -> None:
        if self.writer is not None:
            self.writer.add_scalar(tag, value, self.step)

    def flush(self) -> None:
        """Put the events so far on disk (with each checkpoint: a resume purges later ones)."""
        if self.writer is not None:
            self.writer.flush()

    def log(self, meter: Meter, lr: float) -> None:
        """The means of ``meter`` as ``train/*`` scalars and on the progress bar."""
        elapsed = max(time.perf_counter() - meter.started, 1e-9)
        loss = meter.loss / meter.steps
        rate = meter.samples / elapsed
        self.scalar("train/loss", loss)
        self.scalar("train/lr", lr)
        self.scalar("train/grad_norm", float(meter.grad_norm or 0.0))
        self.scalar("train/dropped_fraction", meter.dropped / max(1, meter.samples))
        self.scalar("train/samples_per_s", rate)
        for name, total in meter.terms.items():
            self.scalar(f"train/loss_{name}", float(total) / meter.steps)
        self.bar.set_postfix(loss=f"{loss:.4f}", lr=f"{lr:.2e}", samples_s=f"{rate:.1f}")
