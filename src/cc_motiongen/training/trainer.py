"""The training loop (paper 10; DESIGN section 6; STYLE point 12).

One linear loop: per micro-batch, conditioning dropout with zeros, autocast forward, the loss
divided by the accumulation steps and a (scaled) backward; per optimizer step, a finiteness check,
unscale, gradient-norm clipping, AdamW, the warmup + cosine schedule (counted in optimizer steps)
and the EMA update; then logging, validation, a sampling smoke check and checkpoints at their
cadences. Exact resume comes from :mod:`cc_motiongen.training.sampler` (data order and every
per-sample draw are functions of the seed, epoch and sample index) and from the checkpoint, which
restores everything else.

Under torchrun (:mod:`cc_motiongen.training.distributed`) the model runs in DDP, each rank takes
``batch_size / world_size`` of every global batch, the step's loss, sample counts and the
preemption flag are summed over ranks once per optimizer step (so every rank checks the same
global loss and stops at the same step), and only rank 0 logs, validates, samples and writes.
The run folder::

    RUN/checkpoints/step-XXXXXXXX/   training checkpoints (cc_motiongen.checkpoint)
    RUN/model/                       the exported inference model (EMA weights)
    RUN/tensorboard/                 TensorBoard event files
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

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
from cc_motiongen.device import resolve_device
from cc_motiongen.errors import (
    CCMGError,
    CheckpointError,
    DistributedError,
    TrainingDivergedError,
)
from cc_motiongen.training.distributed import DistContext
from cc_motiongen.training.losses import StructureWeights, structure_loss
from cc_motiongen.training.sampler import (
    SEED_MASK,
    STREAM_SAMPLING,
    ResumableSampler,
    TrainData,
    collate_draws,
    sample_seed,
    validation_keys,
)
from cc_motiongen.training.schedule import EMA, amp_dtype, lr_factor, planned_steps

TENSORBOARD_DIR = "tensorboard"
SAMPLE_CHECK_STEPS = 10  # DDIM steps of the smoke sample (enough to exercise the sampler)
SAMPLE_CHECK_BATCH = 2
# Test-only: every rank writes its final weights to
# ``<dir>/rank<r>.safetensors`` so that a test can compare the ranks of a torchrun job.
STATE_DUMP_ENV = "MOTIONGEN_TEST_STATE_DIR"
log = logging.getLogger(__name__)


class SampleCheckError(CCMGError):
    """The sampling smoke check produced a non-finite value or a wrong shape."""


@dataclass(frozen=True)
class TrainResult:
    step: int
    epoch: int
    loss: float
    checkpoint: Path | None  # None on ranks other than 0 (they write nothing)
    model_dir: Path | None
    preempted: bool
    rank: int = 0


@dataclass
class Meter:
    """Running sums between two log lines (tensors are read only when logged)."""

    loss: float = 0.0
    steps: int = 0
    samples: int = 0
    dropped: int = 0
    grad_norm: torch.Tensor | None = None
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    started: float = field(default_factory=time.perf_counter)


@dataclass
class Window:
    """The micro-batches of the current accumulation window."""

    micro: int = 0
    loss: torch.Tensor | None = None
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    samples: int = 0
    dropped: int = 0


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
        from cc_motiongen.model.denoiser import build_denoiser
        from cc_motiongen.model.diffusion import GaussianDiffusion

        self.settings, self.cfg, self.data = settings, settings.training, data
        self.run_dir, self.storage = Path(run_dir), storage
        self.dist = dist or DistContext()
        self.local_batch = self.dist.local_batch(self.cfg.batch_size)
        self.device = (
            self.dist.device if self.dist.enabled else torch.device(resolve_device(settings.device))
        )
        self.amp_dtype = amp_dtype(self.cfg.precision, self.device.type)
        torch.manual_seed(self.cfg.seed)  # the initial weights are a function of the seed
        self.model = build_denoiser(settings.unet).to(self.device)  # the bare module: saved
        self.diffusion = GaussianDiffusion(settings.diffusion).to(self.device)
        self.ema = EMA(self.model, self.cfg.ema_decay)
        self.params = list(self.model.parameters())
        # What the training forward runs: DDP around the model under torchrun (context FiLM
        # layers get no gradient without a context, which DDP must be told about).
        self.net = self.dist.wrap(self.model, find_unused=settings.unet.context_dim > 0)
        self.optimizer = torch.optim.AdamW(
            self.model.parameters(),
            lr=self.cfg.lr,
            betas=self.cfg.betas,
            weight_decay=self.cfg.weight_decay,
        )
        self.total_steps = planned_steps(settings, data.samples_per_epoch)
        warmup, total = self.cfg.warmup_steps, self.total_steps
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda s: lr_factor(s, warmup, total)
        )
        scaled = self.amp_dtype == torch.float16
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=scaled)
        self.structure = StructureWeights.from_config(self.cfg)
        self.epoch = self.step = self.position = self.samples_seen = 0
        self.saved_step: int | None = None
        self.saved_path: Path | None = None
        self.stop_signal: int | None = None
        self.stop_agreed = False  # distributed: some rank had a stop signal at the last sum
        self.stop_sample = 0  # where the sample stream ends (global samples)
        self.last_loss = math.nan
        self.writer: SummaryWriter | None = None
        self._val_loader: DataLoader | None = None
        self._window, self._meter = Window(), Meter()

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
        self.epoch, self.step, self.position, self.samples_seen = (
            p.epoch,
            p.step,
            p.position,
            p.samples_seen,
        )
        self.saved_step, self.saved_path = p.step, path
        ckpt.rng.restore()

    def save(self) -> Path | None:
        """Write a checkpoint of the current optimizer step (once per step; rank 0 only)."""
        if not self.dist.is_main:
            return None
        if self.saved_step == self.step and self.saved_path is not None:
            return self.saved_path
        ckpt = TrainingCheckpoint(
            progress=Progress(self.epoch, self.step, self.position, self.samples_seen),
            settings=settings_to_dict(self.settings),
            normalizer=self.data.normalizer.to_dict(),
            model=unwrapped_state(self.model),
            ema=unwrapped_state(self.ema.module),
            optimizer=self.optimizer.state_dict(),
            scheduler=self.scheduler.state_dict(),
            scaler=self.scaler.state_dict(),
            rng=RngState.capture(),
        )
        self.saved_path = save_checkpoint(
            self.run_dir, ckpt, keep_last=self.settings.run.keep_last, storage=self.storage
        )
        self.saved_step = self.step
        if self.writer is not None:
            self.writer.flush()
        return self.saved_path

    def export(self) -> Path:
        """Write RUN/model: EMA weights, config and normalisation."""
        return export_model(
            self.run_dir / MODEL_DIR,
            weights=unwrapped_state(self.ema.module),
            settings=settings_to_dict(self.settings),
            normalizer=self.data.normalizer.to_dict(),
            step=self.step,
            storage=self.storage,
        )

    # ------------------------------------------------------------ data

    def _loader(self, dataset: Any, sampler: Any, batch_size: int) -> DataLoader:
        # A private generator keeps DataLoader start-up off the global torch RNG, which a resumed
        # run restores exactly (an extra draw at a resume point would shift it). Items are pure
        # functions of their keys, so any number of workers yields the same batches.
        gen = torch.Generator().manual_seed(self.cfg.seed & SEED_MASK)
        workers = self.settings.run.num_workers
        return DataLoader(
            dataset,
            batch_size=batch_size,
            sampler=sampler,
            collate_fn=collate_draws,
            num_workers=workers,
            generator=gen,
            pin_memory=self.device.type == "cuda",
        )

    def _batches(self) -> Iterator[dict[str, Any]]:
        """This rank's batches from the current (epoch, position) on; the position advances.

        One stream across epochs (batches straddle epoch ends), so every batch is full and the
        loader's workers never drain at an epoch boundary; it ends with the run's samples.
        Positions count global samples: each rank's batch is its share of a global batch.
        """
        size, world, cfg = self.data.samples_per_epoch, self.dist.world_size, self.cfg
        stop = self.total_steps * cfg.grad_accum * cfg.batch_size
        if self.settings.run.epochs is not None:
            stop = min(stop, self.settings.run.epochs * size)
        self.stop_sample = stop - stop % world  # equal shares: the same micro-batches per rank
        consumed = min(self.epoch * size + self.position, self.stop_sample)
        if consumed % world:
            raise DistributedError(
                "the checkpoint's data position does not split over the ranks",
                expected=f"a multiple of {world}",
                found=consumed,
            )
        sampler = ResumableSampler(
            size,
            seed=cfg.seed,
            start=consumed // world,
            stop=self.stop_sample // world,
            rank=self.dist.rank,
            world_size=world,
        )
        for batch in self._loader(self.data.train, sampler, self.local_batch):
            consumed += len(batch["t"]) * world
            self.epoch, self.position = divmod(consumed, size)
            yield batch

    def _stream_done(self) -> bool:
        return self.epoch * self.data.samples_per_epoch + self.position >= self.stop_sample

    def _should_stop(self) -> bool:
        """Single process: a signal arrived. Several ranks: one had, at the last sum."""
        return self.stop_agreed if self.dist.enabled else self.stop_signal is not None

    # ------------------------------------------------------------ the loop

    def fit(self) -> TrainResult:
        """Train until run.max_steps / run.epochs, or until SIGTERM."""
        # TensorBoard hides the events a killed run wrote after the step we continue from
        # (all of them for a fresh start: such a run never reached a checkpoint).
        purge = self.step + 1 if self.step else 0
        if self.dist.is_main:  # only rank 0 logs and writes
            self.writer = SummaryWriter(str(self.run_dir / TENSORBOARD_DIR), purge_step=purge)
        bar = tqdm(
            total=self.total_steps,
            initial=self.step,
            unit="step",
            desc="train",
            disable=None if self.dist.is_main else True,
            dynamic_ncols=True,
        )
        self._window, self._meter = Window(), Meter()
        try:
            with self._sigterm_saves():
                self.model.train()
                # (several ranks decide together, at the first optimizer step's sum)
                if self.step < self.total_steps and (self.dist.enabled or not self._should_stop()):
                    self._loop(bar)
            return self._finish()
        finally:
            bar.close()
            if self.writer is not None:
                self.writer.close()

    def _loop(self, bar: tqdm) -> None:
        for batch in self._batches():
            # DDP averages gradients only at the last micro-batch of a window (or of the run)
            last = self._window.micro + 1 == self.cfg.grad_accum or self._stream_done()
            with self._grad_sync(last):
                self._accumulate(batch, self._window)
            if self._window.micro < self.cfg.grad_accum:
                continue
            self._optimizer_step(bar)
            # Stop only at an optimizer step: no batch is drawn that the position would skip.
            if self.step >= self.total_steps or self._should_stop():
                return
        if self._window.micro:  # the epochs ran out inside a window: a shorter last window
            self._optimizer_step(bar)

    def _grad_sync(self, sync: bool) -> AbstractContextManager[Any]:
        no_sync = getattr(self.net, "no_sync", None)
        return nullcontext() if sync or no_sync is None else no_sync()

    def _accumulate(self, batch: dict[str, Any], window: Window) -> None:
        dev = self.device
        x_start = batch["motion"].to(dev, non_blocking=True)  # (B, 25, F)
        audio = batch["audio"].to(dev, non_blocking=True)  # (B, D, F)
        t = batch["t"].to(dev, non_blocking=True)  # (B,)
        noise = batch["noise"].to(dev, non_blocking=True)  # (B, 25, F)
        drop = batch["drop"]  # (B,) bool, drawn per sample
        audio = audio.masked_fill(drop.to(dev)[:, None, None], 0.0)  # conditioning dropout
        with torch.autocast(dev.type, dtype=self.amp_dtype, enabled=self.amp_dtype is not None):
            out = self.diffusion.training_losses(self.net, x_start, t, noise, audio)
            loss = out.loss
            if self.structure.enabled:
                fps = batch["fps"].to(dev)  # (B,) frames per second after resampling
                extra = structure_loss(out.x0_pred, self.data.normalizer, fps, self.structure)
                loss = loss + extra.total
                for name, value in extra.terms.items():
                    window.terms[name] = window.terms.get(name, 0.0) + value.detach()
        self.scaler.scale(loss / self.cfg.grad_accum).backward()
        window.loss = loss.detach() if window.loss is None else window.loss + loss.detach()
        window.micro += 1
        window.samples += int(t.shape[0])
        window.dropped += int(drop.sum())

    def _step_totals(self, window: Window) -> tuple[float, int, int]:
        """(mean loss, samples, dropped conditions) of the step over every rank.

        Under torchrun one sum over ranks carries the loss, the counts and this rank's stop
        flag, so every rank sees the same global loss and agrees on stopping at this step.
        """
        assert window.loss is not None
        if not self.dist.enabled:
            return float(window.loss) / window.micro, window.samples, window.dropped
        flag = float(self.stop_signal is not None)
        local = torch.tensor([window.samples, window.dropped, flag], dtype=torch.float64)
        stats = torch.cat([window.loss.detach().double().reshape(1).cpu(), local])
        loss_sum, samples, dropped, stops = self.dist.sum(stats).tolist()
        self.stop_agreed = self.stop_agreed or stops > 0
        return loss_sum / self.dist.world_size / window.micro, int(samples), int(dropped)

    def _optimizer_step(self, bar: tqdm) -> None:
        window, meter = self._window, self._meter
        loss, samples, dropped = self._step_totals(window)
        if not math.isfinite(loss):  # nothing of this step reaches a checkpoint
            raise TrainingDivergedError(self.step + 1, loss, file=self.run_dir)
        self.scaler.unscale_(self.optimizer)  # clip the true gradients, not the scaled ones
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, self.cfg.grad_clip, foreach=True)
        lr = self.optimizer.param_groups[0]["lr"]
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.optimizer.zero_grad(set_to_none=True)
        self.scheduler.step()
        self.ema.update()
        self.step += 1
        self.samples_seen += samples
        self.last_loss = loss
        meter.loss += loss
        meter.steps += 1
        meter.samples += samples
        meter.dropped += dropped
        meter.grad_norm = grad_norm
        for name, value in window.terms.items():
            meter.terms[name] = meter.terms.get(name, 0.0) + value / window.micro
        self._window = Window()
        bar.update(1)
        self._cadences(bar, lr)

    def _cadences(self, bar: tqdm, lr: float) -> None:
        step, cfg = self.step, self.settings.run
        if not self.dist.is_main:
            return  # the other ranks go on to the next step and wait for rank 0 there
        if step % cfg.log_every == 0:
            self._log(self._meter, bar, lr)
            self._meter = Meter()
        if self.data.val is not None and step % cfg.val_every == 0:
            self._scalar("val/loss", self.validation_loss(self.model))
            self._scalar("val/loss_ema", self.validation_loss(self.ema.module))
        if step % cfg.sample_every == 0:
            self._scalar("sample/abs_max", self.sample_check())
        if step % cfg.checkpoint_every == 0:
            self.save()

    def _finish(self) -> TrainResult:
        self.dist.check_in_sync(self.model)  # what rank 0 saves is what every rank holds
        _dump_state_for_tests(self.model, self.dist.rank)
        checkpoint = self.save()  # always a checkpoint at the last step
        preempted = self._should_stop()
        model_dir = None
        if not preempted and self.dist.is_main:
            self._scalar("sample/abs_max", self.sample_check())
            model_dir = self.export()
        self.dist.barrier()  # no rank leaves before rank 0 has written (and uploaded) everything
        return TrainResult(
            step=self.step,
            epoch=self.epoch,
            loss=self.last_loss,
            checkpoint=checkpoint,
            model_dir=model_dir,
            preempted=preempted,
            rank=self.dist.rank,
        )

    # ------------------------------------------------------------ logging and checks

    def _scalar(self, tag: str, value: float) -> None:
        if self.writer is not None:
            self.writer.add_scalar(tag, value, self.step)

    def _log(self, meter: Meter, bar: tqdm, lr: float) -> None:
        elapsed = max(time.perf_counter() - meter.started, 1e-9)
        loss = meter.loss / meter.steps
        rate = meter.samples / elapsed
        self._scalar("train/loss", loss)
        self._scalar("train/lr", lr)
        self._scalar("train/grad_norm", float(meter.grad_norm or 0.0))
        self._scalar("train/dropped_fraction", meter.dropped / max(1, meter.samples))
        self._scalar("train/samples_per_s", rate)
        for name, total in meter.terms.items():
            self._scalar(f"train/loss_{name}", float(total) / meter.steps)
        bar.set_postfix(loss=f"{loss:.4f}", lr=f"{lr:.2e}", samples_s=f"{rate:.1f}")

    @torch.no_grad()
    def validation_loss(self, module: torch.nn.Module) -> float:
        """Mean diffusion loss on the held-out tracks, with the same draws every time."""
        assert self.data.val is not None
        was_training = module.training
        module.eval()
        keys = validation_keys(len(self.data.val), self.cfg.seed)
        total, count = 0.0, 0
        if self._val_loader is None:
            self._val_loader = self._loader(self.data.val, keys, self.cfg.batch_size)
        for batch in self._val_loader:
            x_start, audio = batch["motion"].to(self.device), batch["audio"].to(self.device)
            t, noise = batch["t"].to(self.device), batch["noise"].to(self.device)
            with torch.autocast(
                self.device.type, dtype=self.amp_dtype, enabled=self.amp_dtype is not None
            ):
                out = self.diffusion.training_losses(module, x_start, t, noise, audio)
            total += float(out.loss) * int(t.shape[0])
            count += int(t.shape[0])
        module.train(was_training)
        return total / max(1, count)

    @torch.no_grad()
    def sample_check(self) -> float:
        """A short DDIM sample with the EMA weights: finite and of the right shape, or an error."""
        source = self.data.val if self.data.val is not None else self.data.train
        keys = validation_keys(min(SAMPLE_CHECK_BATCH, len(source)), self.cfg.seed)
        batch = collate_draws([source[k] for k in keys])
        audio = batch["audio"].to(self.device)
        shape = tuple(batch["motion"].shape)
        gens = [
            torch.Generator(self.device).manual_seed(
                sample_seed(self.cfg.seed, STREAM_SAMPLING, self.step, k)
            )
            for k in range(shape[0])
        ]
        sampling = self.settings.sampling
        x = self.diffusion.ddim_sample(
            self.ema.module,
            shape,
            audio=audio,
            generators=gens,
            steps=min(sampling.steps, SAMPLE_CHECK_STEPS),
            eta=sampling.eta,
            guidance_scale=sampling.guidance_scale,
            clip=None,
        )
        if tuple(x.shape) != shape:
            raise SampleCheckError("sample has the wrong shape", expected=shape, found=x.shape)
        if not torch.isfinite(x).all():
            raise SampleCheckError(
                f"sample at optimizer step {self.step} has non-finite values",
                file=self.run_dir,
                expected="finite values",
            )
        return float(x.abs().max())

    @contextmanager
    def _sigterm_saves(self) -> Iterator[None]:
        """SIGTERM (preemption) stops the loop at the next optimizer step, which is saved."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def on_sigterm(signum: int, frame: Any) -> None:
            self.stop_signal = signum

        previous = signal.signal(signal.SIGTERM, on_sigterm)
        try:
            yield
        finally:
            signal.signal(signal.SIGTERM, previous)


def _dump_state_for_tests(model: torch.nn.Module, rank: int) -> None:
    """Test-only (``MOTIONGEN_TEST_STATE_DIR``): this rank's final weights, outside the run."""
    folder = os.environ.get(STATE_DUMP_ENV)
    if folder:
        from safetensors.torch import save_file

        state = {k: v.detach().cpu().contiguous() for k, v in unwrapped_state(model).items()}
        save_file(state, str(Path(folder) / f"rank{rank}.safetensors"))
