"""The training loop (docs/training.md).

:meth:`Trainer.fit` is one linear loop, as nanoGPT's ``train.py``: per optimizer step the
micro-batches of its accumulation window (conditioning dropout with zeros, autocast forward,
the loss divided by the accumulation steps, a (scaled) backward), a finiteness check, unscale
and gradient-norm clipping, AdamW, the warmup + cosine schedule (counted in optimizer steps),
the EMA update, then logging, validation, a sampling smoke check and checkpoints at their
cadences. TensorBoard and the progress bar (:mod:`.monitor`), the checks (:mod:`.checks`) and
SIGTERM are helpers it calls. Exact resume comes from :mod:`.data_order` (data order and every
per-sample draw are functions of the seed, epoch and sample index) and from the checkpoint,
which restores everything else.

Under torchrun (:mod:`.distributed`) the model runs in DDP, each rank takes
``batch_size / world_size`` of every global batch, the step's loss, sample counts and the
preemption flag are summed over ranks once per optimizer step (so every rank checks the same
global loss and stops at the same step), and only rank 0 logs, validates, samples and writes.
The run folder::

    RUN/checkpoints/step-XXXXXXXX/   training checkpoints (cc_motiongen.checkpoint)
    RUN/model/                       the exported inference model (EMA weights)
    RUN/tensorboard/                 TensorBoard event files
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterable, Iterator
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader, Dataset

from cc_motiongen.checkpoint.exported import MODEL_DIR, export_model
from cc_motiongen.checkpoint.folder import CheckpointStorage
from cc_motiongen.checkpoint.tensors import unwrapped_state
from cc_motiongen.checkpoint.training import (
    Progress,
    RngState,
    TrainingCheckpoint,
    save_checkpoint,
)
from cc_motiongen.config import Settings, settings_to_dict
from cc_motiongen.device import autocast, resolve_device
from cc_motiongen.distributed import DistContext
from cc_motiongen.errors import CheckpointError, DistributedError, TrainingDivergedError
from cc_motiongen.model.denoiser import build_denoiser
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.training.checks import sample_check, validation_loss
from cc_motiongen.training.data_order import ResumableOrder, SampleKey, validation_keys
from cc_motiongen.training.losses import StructureWeights, structure_loss
from cc_motiongen.training.monitor import Monitor
from cc_motiongen.training.preemption import StopRequest, sigterm_stops
from cc_motiongen.training.schedule import EMA, amp_dtype, lr_factor, planned_steps
from cc_motiongen.training.tally import Meter, MicroBatch, StepTotals, Window
from cc_motiongen.training.train_data import TrainData, batch_loader, with_context


@dataclass(frozen=True)
class TrainResult:
    step: int
    epoch: int
    loss: float
    checkpoint: Path | None  # None on ranks other than 0 (they write nothing)
    model_dir: Path | None
    preempted: bool
    rank: int = 0


class Trainer:
    """Owns the model, EMA, optimizer, schedule and scaler of one run, and runs the loop."""

    def __init__(
        self,
        settings: Settings,
        data: TrainData,
        run_dir: str | Path,
        *,
        storage: CheckpointStorage | None = None,
        dist: DistContext | None = None,
    ) -> None:
        self.settings, self.cfg, self.data = settings, settings.training, data
        self.run_dir, self.storage = Path(run_dir), storage
        self.dist = dist or DistContext()
        self.local_batch = self.dist.local_batch(self.cfg.batch_size)
        self.device = (
            self.dist.device if self.dist.enabled else torch.device(resolve_device(settings.device))
        )
        self.amp_dtype = amp_dtype(self.cfg.precision, self.device.type)
        # The model's input widths are the data's; stored with it, not in settings.
        self.unet = data.unet_config(settings.unet)
        torch.manual_seed(self.cfg.seed)  # the initial weights are a function of the seed
        self.model = build_denoiser(self.unet).to(self.device)  # the bare module: saved
        self.diffusion = GaussianDiffusion(settings.diffusion).to(self.device)
        self.ema = EMA(self.model, self.cfg.ema_decay)
        self.params = list(self.model.parameters())
        # What the training forward runs: DDP around the model under torchrun (context FiLM
        # layers get no gradient without a context, which DDP must be told about).
        self.net = self.dist.wrap(self.model, find_unused=self.unet.context_dim > 0)
        # foreach: one multi-tensor call per update instead of a Python loop over the ~100
        # parameters (PyTorch's choice on CUDA, not on the CPU); bitwise the same weights as the
        # per-tensor loop and faster on the CPU (benchmarks/bench_train.py prints both).
        self.optimizer = torch.optim.AdamW(
            self.model.parameters(),
            lr=self.cfg.lr,
            betas=self.cfg.betas,
            weight_decay=self.cfg.weight_decay,
            foreach=True,
        )
        self.total_steps = planned_steps(settings, data.samples_per_epoch)
        warmup, total = self.cfg.warmup_steps, self.total_steps
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda s: lr_factor(s, warmup, total)
        )
        scaled = self.amp_dtype == torch.float16
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=scaled)
        self.structure = StructureWeights.from_config(self.cfg)
        self.stop_sample = self._stream_end()
        self.val_loader = None if data.val is None else self._validation_loader()
        self.epoch = self.step = self.position = self.samples_seen = 0  # the progress
        self.saved: tuple[int, Path] | None = None  # (step, folder) of the last checkpoint

    # ------------------------------------------------------------ state

    def restore(self, ckpt: TrainingCheckpoint, path: Path) -> None:
        """Continue from a checkpoint: weights, EMA, optimizer, schedule, scaler, RNG, position."""
        try:
            self.model.load_state_dict(ckpt.model)
            self.ema.module.load_state_dict(ckpt.ema)
            self.optimizer.load_state_dict(ckpt.optimizer)
        except (RuntimeError, ValueError) as exc:  # torch's mismatch errors
            raise CheckpointError(
                "the checkpoint's model or optimizer state does not fit this model (another "
                f"architecture, or a version whose parameters differ): {exc}; resume it with the "
                "version that wrote it, or start a new run",
                file=path,
            ) from exc
        self.scheduler.load_state_dict(ckpt.scheduler)
        if ckpt.scaler:
            self.scaler.load_state_dict(ckpt.scaler)
        p = ckpt.progress
        self.epoch, self.step, self.position = p.epoch, p.step, p.position
        self.samples_seen, self.saved = p.samples_seen, (p.step, path)
        ckpt.rng.restore()

    def save(self) -> Path | None:
        """Write a checkpoint of the current optimizer step (once per step; rank 0 only)."""
        if not self.dist.is_main:
            return None
        if self.saved is not None and self.saved[0] == self.step:
            return self.saved[1]
        ckpt = TrainingCheckpoint(
            progress=Progress(self.epoch, self.step, self.position, self.samples_seen),
            settings=self.stored_settings(),
            normalizer=self.data.normalizer.to_dict(),
            model=unwrapped_state(self.model),
            ema=unwrapped_state(self.ema.module),
            optimizer=self.optimizer.state_dict(),
            scheduler=self.scheduler.state_dict(),
            scaler=self.scaler.state_dict(),
            rng=RngState.capture(),
        )
        path = save_checkpoint(
            self.run_dir, ckpt, keep_last=self.settings.run.keep_last, storage=self.storage
        )
        self.saved = (self.step, path)
        return path

    def export(self) -> Path:
        """Write RUN/model: EMA weights, config and normalisation."""
        return export_model(
            self.run_dir / MODEL_DIR,
            weights=unwrapped_state(self.ema.module),
            settings=self.stored_settings(),
            normalizer=self.data.normalizer.to_dict(),
            step=self.step,
            storage=self.storage,
        )

    def stored_settings(self) -> dict[str, Any]:
        """The settings stored with the model: the run's, with the unet config the model was
        built from (the data's widths), so that loading it rebuilds this model."""
        doc = settings_to_dict(self.settings)
        doc["unet"] = json.loads(self.unet.model_dump_json())
        return doc

    # ------------------------------------------------------------ the loop

    def fit(self) -> TrainResult:
        """Train until run.max_steps / run.epochs, or until SIGTERM."""
        run, main, loss = self.settings.run, self.dist.is_main, math.nan
        with sigterm_stops(self.dist.enabled) as stop, self._monitor() as monitor:
            meter = Meter()
            self.model.train()
            fresh = self.step < self.total_steps and not stop.now
            for window in self._windows() if fresh else ():
                # forward and backward of each micro-batch; DDP averages gradients at the last
                acc = Window()
                for i, batch in enumerate(window):
                    with self._grad_sync(i == len(window) - 1):
                        acc.add(self._forward_backward(batch))
                totals = self._step_totals(acc, stop)  # one sum over the ranks
                loss = totals.loss
                if not math.isfinite(loss):  # nothing of this step reaches a checkpoint
                    raise TrainingDivergedError(self.step + 1, loss, file=self.run_dir)
                self.scaler.unscale_(self.optimizer)  # clip the true gradients, not the scaled
                grad_norm = torch.nn.utils.clip_grad_norm_(
                    self.params, self.cfg.grad_clip, foreach=True
                )
                lr = self.optimizer.param_groups[0]["lr"]
                # the optimizer step, then the schedule and the EMA (counted in optimizer steps)
                self.scaler.step(self.optimizer)
                self.scaler.update()
                self.optimizer.zero_grad(set_to_none=True)
                self.scheduler.step()
                self.ema.update()
                self.step += 1
                self.samples_seen += totals.samples
                meter.add(totals, grad_norm, acc)
                monitor.advance(self.step)
                # the cadences, on rank 0 (the other ranks wait for it at the next step's sum)
                if main and self.step % run.log_every == 0:
                    monitor.log(meter, lr)
                    meter = Meter()
                if main and self.val_loader is not None and self.step % run.val_every == 0:
                    monitor.scalar("val/loss", self._validation_loss(self.model))
                    monitor.scalar("val/loss_ema", self._validation_loss(self.ema.module))
                if main and self.step % run.sample_every == 0:
                    monitor.scalar("sample/abs_max", self._sample_check())
                if main and self.step % run.checkpoint_every == 0:
                    self.save()
                    monitor.flush()
                # stop only at an optimizer step: no batch is drawn that the position would skip
                if self.step >= self.total_steps or stop.now:
                    break
            stop.release()  # a SIGTERM while finishing ends the process, as without a handler
            return self._finish(monitor, stop.now, loss)

    def _forward_backward(self, batch: dict[str, Any]) -> MicroBatch:
        """One micro-batch: conditioning dropout, autocast forward, loss / grad_accum backward."""
        dev = self.device
        x_start = batch["motion"].to(dev, non_blocking=True)  # (B, 25, F)
        audio = batch["audio"].to(dev, non_blocking=True)  # (B, D, F)
        t = batch["t"].to(dev, non_blocking=True)  # (B,)
        noise = batch["noise"].to(dev, non_blocking=True)  # (B, 25, F)
        drop = batch["drop"]  # (B,) bool, drawn per sample
        audio = audio.masked_fill(drop.to(dev)[:, None, None], 0.0)  # conditioning dropout
        terms: dict[str, torch.Tensor] = {}
        net = with_context(self.net, batch, dev)  # a context model: the batch's histories
        with autocast(self.amp_dtype or torch.float32, dev.type):
            out = self.diffusion.training_losses(net, x_start, t, noise, audio)
            loss = out.loss
            if self.structure.enabled:
                fps = batch["fps"].to(dev)  # (B,) frames per second after resampling
                extra = structure_loss(out.x0_pred, self.data.normalizer, fps, self.structure)
                loss = loss + extra.total
                terms = {name: value.detach() for name, value in extra.terms.items()}
        self.scaler.scale(loss / self.cfg.grad_accum).backward()
        return MicroBatch(loss.detach(), terms, int(t.shape[0]), int(drop.sum()))

    def _step_totals(self, window: Window, stop: StopRequest) -> StepTotals:
        """The step's mean loss and counts over every rank.

        Under torchrun one sum over ranks carries the loss, the counts and this rank's stop
        flag, so every rank sees the same global loss and agrees on stopping at this step.
        """
        assert window.loss is not None
        if not self.dist.enabled:
            return StepTotals(float(window.loss) / window.micro, window.samples, window.dropped)
        flag = float(stop.signal is not None)
        local = torch.tensor([window.samples, window.dropped, flag], dtype=torch.float64)
        stats = torch.cat([window.loss.detach().double().reshape(1).cpu(), local])
        loss_sum, samples, dropped, stops = self.dist.sum(stats).tolist()
        stop.agreed = stop.agreed or stops > 0
        mean = loss_sum / self.dist.world_size / window.micro
        return StepTotals(mean, int(samples), int(dropped))

    def _finish(self, monitor: Monitor, preempted: bool, loss: float) -> TrainResult:
        self.dist.check_in_sync(self.model)  # what rank 0 saves is what every rank holds
        checkpoint = self.save()  # always a checkpoint at the last step
        monitor.flush()
        model_dir = None
        if not preempted and self.dist.is_main:
            monitor.scalar("sample/abs_max", self._sample_check())
            model_dir = self.export()
        self.dist.barrier()  # no rank leaves before rank 0 has written (and uploaded) everything
        return TrainResult(
            step=self.step,
            epoch=self.epoch,
            loss=loss,
            checkpoint=checkpoint,
            model_dir=model_dir,
            preempted=preempted,
            rank=self.dist.rank,
        )

    # ------------------------------------------------------------ helpers of the loop

    def _monitor(self) -> Monitor:
        enabled = self.dist.is_main  # only rank 0 logs and writes
        return Monitor(self.run_dir, step=self.step, total_steps=self.total_steps, enabled=enabled)

    def _grad_sync(self, sync: bool) -> AbstractContextManager[Any]:
        no_sync = getattr(self.net, "no_sync", None)
        return nullcontext() if sync or no_sync is None else no_sync()

    def _validation_loss(self, module: torch.nn.Module) -> float:
        assert self.val_loader is not None
        return validation_loss(module, self.diffusion, self.val_loader, self.device, self.amp_dtype)

    def _sample_check(self) -> float:
        """A short DDIM sample with the EMA weights (held-out phrases when there are some)."""
        source = self.data.val if self.data.val is not None else self.data.train
        return sample_check(
            self.ema.module,
            self.diffusion,
            source,
            self.settings.sampling,
            seed=self.cfg.seed,
            step=self.step,
            device=self.device,
            run_dir=self.run_dir,
        )

    # ------------------------------------------------------------ data

    def _loader(self, dataset: Dataset, order: Iterable[SampleKey], batch: int) -> DataLoader:
        workers, pin = self.settings.run.num_workers, self.device.type == "cuda"
        return batch_loader(
            dataset,
            order,
            batch,
            seed=self.cfg.seed,
            workers=workers,
            pin=pin,
            prefetch=self.settings.data.prefetch,
        )

    def _validation_loader(self) -> DataLoader:
        assert self.data.val is not None
        keys = validation_keys(len(self.data.val), self.cfg.seed)
        return self._loader(self.data.val, keys, self.cfg.batch_size)

    def _stream_end(self) -> int:
        """Where the sample stream ends (global samples): the run's steps or epochs, in equal
        shares of the ranks (the same micro-batches on every rank)."""
        cfg, world = self.cfg, self.dist.world_size
        stop = self.total_steps * cfg.grad_accum * cfg.batch_size
        if self.settings.run.epochs is not None:
            stop = min(stop, self.settings.run.epochs * self.data.samples_per_epoch)
        return stop - stop % world

    def _windows(self) -> Iterator[list[dict[str, Any]]]:
        """The micro-batches of each optimizer step: ``grad_accum`` of them, fewer in a last
        window when the epochs run out inside it."""
        batches = self._batches()
        while window := list(itertools.islice(batches, self.cfg.grad_accum)):
            yield window

    def _batches(self) -> Iterator[dict[str, Any]]:
        """This rank's batches from the current (epoch, position) on; the position advances.

        One stream across epochs (batches straddle epoch ends), so every batch is full and the
        loader's workers never drain at an epoch boundary; it ends with the run's samples.
        Positions count global samples: each rank's batch is its share of a global batch.
        """
        size, world = self.data.samples_per_epoch, self.dist.world_size
        consumed = min(self.epoch * size + self.position, self.stop_sample)
        if consumed % world:
            raise DistributedError(
                "the checkpoint's data position does not split over the ranks",
                expected=f"a multiple of {world}",
                found=consumed,
            )
        order = ResumableOrder(
            size,
            seed=self.cfg.seed,
            start=consumed // world,
            stop=self.stop_sample // world,
            rank=self.dist.rank,
            world_size=world,
        )
        for batch in self._loader(self.data.train, order, self.local_batch):
            consumed += len(batch["t"]) * world
            self.epoch, self.position = divmod(consumed, size)
            yield batch
