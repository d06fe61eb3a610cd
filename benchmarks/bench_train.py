"""Training throughput: our trainer against a bare loop on the same model (docs/training.md).

Prints one JSON line with ``ours_samples_per_s``, ``bare_samples_per_s``, ``ratio`` and, like
for like, ``bare_foreach_samples_per_s`` and ``ratio_vs_bare_foreach``:

* ours: :class:`~cc_motiongen.training.trainer.Trainer` on a built-in corpus written to disk,
  with everything a run does per step: data loading from the files, per-sample seeded draws,
  conditioning dropout, the LR schedule, clipping, EMA, the progress bar and TensorBoard logging
  (``run.log_every``); validation, sampling checks and checkpoints are left to their usual
  sparse cadences (none fall inside the timed steps);
* bare: forward + backward + AdamW step of the same model on batches built beforehand, with
  PyTorch's default AdamW (a per-tensor loop on the CPU) and, like for like, with the
  multi-tensor (``foreach``) AdamW the trainer uses (``ratio_vs_bare_foreach``).

Both are timed the same way: the interval between consecutive optimizer steps after the warm-up
(``Optimizer.register_step_post_hook``), on the wall clock or, with ``--clock cpu``, on this
process's CPU time (with ``--threads 1`` a fair measure of work on a shared CPU machine, where
other processes stall the wall clock at random; data loading runs in this process). The rate is
the batch size over the median interval, which shrugs off stalls (mean-based rates are printed
too); the two loops alternate ``--repeats`` times and the best of each is reported.
Target: ratio >= 0.9.

Every option defaults to the settings' default (``data.cache auto``, ``data.prefetch``), so a
plain run measures the default path. The device line (``{"kind": "device", ...}``) comes first;
the result line names the cache mode ``auto`` chose and the load average (the machine is shared).

Run: ``python benchmarks/bench_train.py [--steps 30 --warmup 5 --batch 8 --frames 128]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cc_motiongen.config import DataConfig, Settings, load_settings
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.device import PRECISIONS, capabilities, resolve_device
from cc_motiongen.model.denoiser import build_denoiser
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.training.data_order import ResumableOrder
from cc_motiongen.training.schedule import amp_dtype
from cc_motiongen.training.train_data import TrainData, collate_draws, prepare_train_data
from cc_motiongen.training.trainer import Trainer


def _settings(args: argparse.Namespace) -> Settings:
    far = args.warmup + args.steps + 1  # no validation, sampling check or checkpoint is timed
    return load_settings(
        device=args.device,
        unet={"base_channels": args.channels},
        data={"target_frames": args.frames, "cache": args.cache, "prefetch": args.prefetch},
        training={"batch_size": args.batch, "precision": args.precision},
        run={
            "max_steps": args.warmup + args.steps,
            "log_every": 10,
            "val_every": far,
            "sample_every": far,
            "checkpoint_every": far,
            "num_workers": args.workers,
        },
    )


class StepClock:
    """Times optimizer steps (and the samples they consumed) with the optimizer's post-step hook."""

    def __init__(
        self,
        optimizer: torch.optim.Optimizer,
        device: torch.device,
        clock: str,
        consumed: Callable[[], int],
    ) -> None:
        self.ticks: list[tuple[float, int]] = []
        self.device, self.consumed = device, consumed
        self.now = time.process_time if clock == "cpu" else time.perf_counter
        optimizer.register_step_post_hook(self._tick)

    def _tick(self, *_: Any) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize()
        self.ticks.append((self.now(), self.consumed()))

    def rates(self, warmup: int) -> tuple[float, float]:
        """(median of the per-step rates, total samples / total time) after the warm-up."""
        times, samples = np.array(self.ticks[warmup - 1 :], dtype=np.float64).T
        dt, ds = np.diff(times), np.diff(samples)
        return float(np.median(ds / dt)), float(ds.sum() / dt.sum())


def ours(
    settings: Settings, data: TrainData, run: Path, warmup: int, clock_kind: str
) -> tuple[float, float]:
    trainer = Trainer(settings, data, run)
    size = data.samples_per_epoch

    def consumed() -> int:  # the position advances as batches are drawn, before their step
        return trainer.epoch * size + trainer.position

    clock = StepClock(trainer.optimizer, trainer.device, clock_kind, consumed)
    trainer.fit()
    return clock.rates(warmup)


def bare(
    settings: Settings,
    data: TrainData,
    warmup: int,
    steps: int,
    clock_kind: str,
    foreach: bool | None = None,
) -> tuple[float, float]:
    device = torch.device(resolve_device(settings.device))
    torch.manual_seed(settings.training.seed)
    model = build_denoiser(data.unet_config(settings.unet)).to(device).train()
    diffusion = GaussianDiffusion(settings.diffusion).to(device)
    cfg = settings.training
    opt = torch.optim.AdamW(
        model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=foreach
    )
    total = (warmup + steps) * cfg.batch_size
    keys = list(ResumableOrder(len(data.train), seed=cfg.seed, stop=total))
    batches = []
    for k in range(warmup + steps):
        chunk = keys[k * cfg.batch_size : (k + 1) * cfg.batch_size]  # the batches ours draws
        batch = collate_draws([data.train[key] for key in chunk])
        batches.append({n: batch[n].to(device) for n in ("motion", "audio", "t", "noise")})
    done = [0]
    clock = StepClock(opt, device, clock_kind, lambda: done[0] * cfg.batch_size)
    dtype = amp_dtype(cfg.precision, device.type)
    scaler = torch.amp.GradScaler(device.type, enabled=dtype == torch.float16)
    for b in batches:
        with torch.autocast(device.type, dtype=dtype, enabled=dtype is not None):
            loss = diffusion.training_losses(
                model, b["motion"], b["t"], b["noise"], b["audio"]
            ).loss
        scaler.scale(loss).backward()
        done[0] += 1
        scaler.step(opt)
        scaler.update()
        opt.zero_grad(set_to_none=True)
    return clock.rates(warmup)


def main() -> None:
    parser = argparse.ArgumentParser(description="trainer vs bare loop throughput")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--frames", type=int, default=128)
    parser.add_argument("--channels", type=int, default=32, help="unet.base_channels")
    parser.add_argument("--tracks", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    defaults = DataConfig()  # the benchmark's defaults are the settings' defaults
    caches = ["auto", "none", "memory", "disk"]
    parser.add_argument("--cache", default=defaults.cache, choices=caches, help="data.cache")
    parser.add_argument("--prefetch", type=int, default=defaults.prefetch, help="data.prefetch")
    parser.add_argument("--workers", type=int, default=0, help="run.num_workers (ours)")
    parser.add_argument("--precision", default="float32", choices=PRECISIONS)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--clock", default="wall", choices=["wall", "cpu"])
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    args = parser.parse_args()
    print(
        json.dumps(
            {"kind": "device", "device": capabilities(resolve_device(args.device)).describe()}
        )
    )
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "corpus"
        settings = _settings(args)
        synth_corpus(root, settings.audio, settings.motion, tracks=args.tracks, progress=False)
        data = prepare_train_data(str(root), settings)
        ours_rates, bare_rates, foreach_rates = [], [], []
        for k in range(args.repeats):
            bare_rates.append(bare(settings, data, args.warmup, args.steps, args.clock))
            ours_rates.append(ours(settings, data, Path(tmp) / f"run{k}", args.warmup, args.clock))
            foreach_rates.append(
                bare(settings, data, args.warmup, args.steps, args.clock, foreach=True)
            )
    best_ours, best_bare = max(r[0] for r in ours_rates), max(r[0] for r in bare_rates)
    best_foreach = max(r[0] for r in foreach_rates)
    print(
        json.dumps(
            {
                "ours_samples_per_s": round(best_ours, 2),
                "bare_samples_per_s": round(best_bare, 2),
                "ratio": round(best_ours / best_bare, 3),
                # like for like: the bare loop with the trainer's multi-tensor AdamW
                "bare_foreach_samples_per_s": round(best_foreach, 2),
                "ratio_vs_bare_foreach": round(best_ours / best_foreach, 3),
                "ours_runs_median_mean": [[round(x, 2) for x in r] for r in ours_rates],
                "bare_runs_median_mean": [[round(x, 2) for x in r] for r in bare_rates],
                "device": resolve_device(settings.device),
                "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
                "batch": args.batch,
                "frames": args.frames,
                "base_channels": args.channels,
                "steps": args.steps,
                "cache": args.cache,
                "cache_resolved": getattr(data.train.base, "cache", None),
                "prefetch": args.prefetch,
                "workers": args.workers,
                "precision": args.precision,
                "clock": args.clock,
                "threads": torch.get_num_threads(),
                "torch": torch.__version__,
                "cpu": platform.processor() or platform.machine(),
                "load_average": [round(x, 2) for x in os.getloadavg()],
            }
        )
    )


if __name__ == "__main__":
    main()
