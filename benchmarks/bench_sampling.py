"""Sampling speed: our DDIM sampler and TemporalUNet against a diffusers baseline (issue 5).

The baseline is what a user would assemble from diffusers, run in float32: ``UNet1DModel``
(4.04 M parameters, ~619 MFLOP per sample-forward at 256 frames) with ``DDIMScheduler`` and
classifier-free guidance as two forwards per step. Ours is configured to within 10 % of its FLOPs
per forward (both counts printed). Both run in one process, interleaved in turns of a few steps
(``Lockstep``), because this machine has bursts of slowdown; repeats give medians, and
``ratio = ours_s / baseline_s`` of the medians.
``overhead_fraction`` is the share of our sampling time spent outside denoiser forwards.

    python benchmarks/bench_sampling.py             # float32 and the fastest accurate mode
    python benchmarks/bench_sampling.py --scaling   # plus candidates (1,4,16,64) x frames
    python benchmarks/bench_sampling.py --architecture   # quality per FLOP of U-Net variants

Every line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import time
from collections.abc import Callable, Iterator
from typing import NamedTuple

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from cc_motiongen.config import DiffusionConfig, SanityConfig, UNetConfig
from cc_motiongen.device import DTYPES, capabilities, precision_context
from cc_motiongen.model.clamp import PhysicalClip, sanity_bounds
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.model.unet import TemporalUNet

MOTION, AUDIO = 25, 163
GUIDANCE = 2.5
ACCURACY_TOLERANCE = 0.02  # relative L2 distance to our float32 samples for an "accurate" mode
FAST_MODES = ("bfloat16", "float16")
LOCKSTEP = 5  # sampling steps per turn when ours and the baseline alternate
# Our model for the comparison: the default architecture (kernel 3, widths 128/128/256, 473
# MFLOP at 256 frames) widened to 144/144/288: 591 MFLOP, within 10 % of the baseline's 619.
COMPARISON = UNetConfig(audio_channels=AUDIO, base_channels=144)


def baseline_unet() -> torch.nn.Module:
    from diffusers import UNet1DModel

    return UNet1DModel(
        sample_size=256, in_channels=MOTION + AUDIO, out_channels=MOTION,
        down_block_types=("DownResnetBlock1D",) * 3, up_block_types=("UpResnetBlock1D",) * 2,
        mid_block_type="MidResTemporalBlock1D", out_block_type="OutConv1DBlock",
        block_out_channels=(64, 128, 256), layers_per_block=1,
        time_embedding_type="positional", use_timestep_embedding=True, act_fn="mish",
        norm_num_groups=8,
    ).eval()  # fmt: skip


def baseline_steps(unet, audio: torch.Tensor, seeds: list[int], steps: int) -> Iterator[float]:
    """DDIM + CFG as a diffusers user writes it: two forwards per step, float32, no_grad.

    A generator that runs one sampling step per ``next()`` and yields its seconds (the set-up is
    counted in the first step), so that it can advance in lockstep with our sampler.
    """
    from diffusers import DDIMScheduler
    from diffusers.utils.torch_utils import randn_tensor

    tick = time.perf_counter()
    scheduler = DDIMScheduler(num_train_timesteps=1000, beta_schedule="squaredcos_cap_v2",
                              clip_sample=False, set_alpha_to_one=True)  # fmt: skip
    scheduler.set_timesteps(steps)
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    x = randn_tensor((len(seeds), MOTION, audio.shape[-1]), generator=gens)
    audio = audio.expand(len(seeds), -1, -1)
    zeros = torch.zeros_like(audio)
    for t in scheduler.timesteps:
        with torch.no_grad():
            cond = unet(torch.cat([x, audio], dim=1), t).sample
            uncond = unet(torch.cat([x, zeros], dim=1), t).sample
            eps = uncond + GUIDANCE * (cond - uncond)
            x = scheduler.step(eps, t, x, eta=0.0).prev_sample
        yield time.perf_counter() - tick
        tick = time.perf_counter()


class Lockstep(torch.nn.Module):
    """Our denoiser, timed; before every ``LOCKSTEP``-th forward the baseline advances as many
    steps (when a partner is set), so both samplers progress together and a burst of machine
    slowdown hits both alike instead of whichever run it falls in. (Alternating every single
    step would make each side start every step with the other's weights in the caches, which
    costs our one batched forward per step more than the baseline's two.)"""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model
        self.partner: Iterator[float] | None = None
        self.forward_s = self.partner_s = 0.0
        self.calls = 0

    def forward(self, *args: torch.Tensor | None) -> torch.Tensor:
        if self.partner is not None and self.calls % LOCKSTEP == 0:
            # as a user runs it: float32, no_grad, no autocast
            with torch.inference_mode(False), torch.no_grad(), torch.autocast("cpu", enabled=False):
                self.partner_s += sum(itertools.islice(self.partner, LOCKSTEP))
        self.calls += 1
        tick = time.perf_counter()
        out = self.model(*args)
        self.forward_s += time.perf_counter() - tick
        return out


def ours_sample(model, diffusion, clip, audio, seeds, steps, precision) -> torch.Tensor:
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    return diffusion.ddim_sample(
        model, (len(seeds), MOTION, audio.shape[-1]), audio=audio, generators=gens, steps=steps,
        eta=0.0, guidance_scale=GUIDANCE, clip=clip, precision=DTYPES[precision],
    )  # fmt: skip


def count(model: torch.nn.Module, call: Callable[[], object]) -> tuple[int, int]:
    """(FLOPs of one sample-forward, parameters), FLOPs as 2 x MACs of convs/linears/attention."""
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        call()
    return counter.get_total_flops(), sum(p.numel() for p in model.parameters())


def ours_counts(model: torch.nn.Module, frames: int) -> tuple[int, int]:
    x, audio = torch.zeros(1, MOTION, frames), torch.zeros(1, AUDIO, frames)
    return count(model, lambda: model(x, torch.zeros(1, dtype=torch.long), audio))


def model_counts(ours: torch.nn.Module, baseline: torch.nn.Module, frames: int) -> dict:
    x, audio = torch.zeros(1, MOTION + AUDIO, frames), torch.zeros(1)
    ours_flops, ours_params = ours_counts(ours, frames)
    base_flops, base_params = count(baseline, lambda: baseline(x, audio))
    return dict(
        ours_flops=ours_flops, baseline_flops=base_flops, ours_params=ours_params,
        baseline_params=base_params, flops_ratio=round(ours_flops / base_flops, 4),
    )  # fmt: skip


class Run(NamedTuple):
    ours_s: float  # our sampler, wall seconds (baseline steps excluded)
    baseline_s: float  # the baseline run in lockstep with it (0 without one)
    overhead_fraction: float  # share of ours_s outside denoiser forwards
    samples: torch.Tensor


class Bench:
    """Our model, the baseline and fixed inputs for one (candidates, frames, steps) setting."""

    def __init__(self, ours, baseline, candidates: int, frames: int, steps: int) -> None:
        self.lockstep = Lockstep(ours)
        self.baseline, self.steps = baseline, steps
        self.diffusion = GaussianDiffusion(DiffusionConfig())
        self.clip = PhysicalClip(np.zeros(MOTION), np.ones(MOTION), *sanity_bounds(SanityConfig()))
        self.audio = torch.randn(1, AUDIO, frames, generator=torch.Generator().manual_seed(0))
        self.seeds = list(range(candidates))

    def run(self, precision: str, with_baseline: bool = True) -> Run:
        lock = self.lockstep
        lock.forward_s = lock.partner_s = 0.0
        lock.calls, lock.partner = 0, None
        if with_baseline:  # (the iterator is drained below; its last step ends there)
            lock.partner = baseline_steps(self.baseline, self.audio, self.seeds, self.steps)
        tick = time.perf_counter()
        x = ours_sample(lock, self.diffusion, self.clip, self.audio, self.seeds, self.steps,
                        precision)  # fmt: skip
        ours_s = time.perf_counter() - tick - lock.partner_s
        if lock.partner is not None:
            lock.partner_s += sum(lock.partner)  # none left when the step counts agree
        return Run(ours_s, lock.partner_s, 1.0 - lock.forward_s / ours_s, x)


def forward_seconds(bench: Bench, precision: str, calls: int = 3) -> float:
    """Median seconds of one guided forward (batch 2N) of our model, after a warm-up call."""
    n, frames = len(bench.seeds), bench.audio.shape[-1]
    x, t = torch.zeros(2 * n, MOTION, frames), torch.full((2 * n,), 500)
    audio = bench.audio.expand(2 * n, -1, -1)
    times = []
    with torch.inference_mode(), precision_context(DTYPES[precision], x):
        for _ in range(calls + 1):
            tick = time.perf_counter()
            bench.lockstep.model(x, t, audio)
            times.append(time.perf_counter() - tick)
    return statistics.median(times[1:])


def fastest_accurate_mode(bench: Bench) -> tuple[str | None, dict[str, dict[str, float]]]:
    """The quickest reduced precision (by forward time) whose samples stay within the tolerance
    of our float32 samples (relative L2 distance)."""
    reference = bench.run("float32", with_baseline=False).samples
    found: dict[str, dict[str, float]] = {}
    for mode in FAST_MODES:
        if capabilities("cpu").supports(mode):
            samples = bench.run(mode, with_baseline=False).samples
            distance = ((samples - reference).norm() / reference.norm()).item()
            found[mode] = dict(relative_l2=round(distance, 5),
                               forward_s=round(forward_seconds(bench, mode), 4))  # fmt: skip
    accurate = [m for m in found if found[m]["relative_l2"] < ACCURACY_TOLERANCE]
    return min(accurate, key=lambda m: found[m]["forward_s"], default=None), found


def compare(bench: Bench, modes: list[str], repeats: int) -> dict[str, dict[str, float]]:
    """Repeats of each mode in lockstep with a baseline run; medians per mode."""
    runs: dict[str, list[Run]] = {m: [] for m in modes}
    for mode in modes:  # warm-up: oneDNN builds its kernels per shape and dtype on first use
        bench.run(mode)
    for _ in range(repeats):
        for mode in modes:
            runs[mode].append(bench.run(mode))
    lines = {}
    for mode, done in runs.items():
        ours_s = statistics.median(r.ours_s for r in done)
        base_s = statistics.median(r.baseline_s for r in done)
        lines[mode] = dict(
            ours_s=round(ours_s, 4), baseline_s=round(base_s, 4), ratio=round(ours_s / base_s, 4),
            overhead_fraction=round(statistics.median(r.overhead_fraction for r in done), 5),
        )  # fmt: skip
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--frames", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--scaling", action="store_true", help="add candidates x frames table")
    parser.add_argument("--architecture", action="store_true", help="quality-per-FLOP sweep only")
    parser.add_argument("--seed", type=int, default=0, help="seed of the architecture sweep")
    parser.add_argument("--sweep-steps", type=int, default=SWEEP_STEPS, help="training steps")
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.architecture:
        return architecture_sweep(args.seed, args.sweep_steps)
    ours, baseline = TemporalUNet(COMPARISON).eval(), baseline_unet()
    counts = model_counts(ours, baseline, args.frames)
    print(json.dumps(dict(kind="models", frames=args.frames, threads=args.threads, **counts)))
    bench = Bench(ours, baseline, args.candidates, args.frames, args.steps)
    fast, accuracy = fastest_accurate_mode(bench)
    print(json.dumps(dict(kind="fast_modes", tolerance=ACCURACY_TOLERANCE, fastest=fast,
                          float32_forward_s=round(forward_seconds(bench, "float32"), 4),
                          **accuracy)))  # fmt: skip
    modes = ["float32"] + ([fast] if fast else [])
    setting = dict(candidates=args.candidates, steps=args.steps, frames=args.frames)
    for mode, line in compare(bench, modes, args.repeats).items():
        print(json.dumps(dict(mode=mode, **setting, **line, ours_flops=counts["ours_flops"],
                              baseline_flops=counts["baseline_flops"], guidance=GUIDANCE,
                              repeats=args.repeats)), flush=True)  # fmt: skip
    if args.scaling:
        scaling(ours, baseline, modes, args.steps, max(1, args.repeats // 2))


def scaling(ours, baseline, modes: list[str], steps: int, repeats: int) -> None:
    for frames in (128, 256, 512):
        counts = model_counts(ours, baseline, frames)
        for candidates in (1, 4, 16, 64):
            bench = Bench(ours, baseline, candidates, frames, steps)
            for mode, line in compare(bench, modes, repeats).items():
                flops = dict(
                    ours_flops=counts["ours_flops"], baseline_flops=counts["baseline_flops"]
                )
                setting = dict(candidates=candidates, steps=steps, frames=frames)
                print(json.dumps(dict(kind="scaling", mode=mode, **setting, **line, **flops)),
                      flush=True)  # fmt: skip


# ---------------------------------------------------------------- quality per FLOP (--architecture)


def arch(base: int, kernel: int, mults: tuple[int, ...], **extra: object) -> dict:
    """UNetConfig overrides of one sweep variant, spelled out so they do not follow the defaults."""
    return dict(base_channels=base, kernel_size=kernel, channel_mults=mults, **extra)


SWEEP = {  # name: k<kernel>_w<base>_<mults>; the default (config.py) is "k3_w128_112"
    "k3_w64_124": arch(64, 3, (1, 2, 4)),
    "k5_w64_124": arch(64, 5, (1, 2, 4)),  # the default until the level-0 width series below
    "k3_w64_124_2blocks": arch(64, 3, (1, 2, 4), num_res_blocks=2),
    "k7_w64_124": arch(64, 7, (1, 2, 4)),
    "k5_w64_134": arch(64, 5, (1, 3, 4)),
    "k5_w64_125": arch(64, 5, (1, 2, 5)),
    "k5_w64_1244": arch(64, 5, (1, 2, 4, 4), attention_levels=(3,)),
    "k5_w72_124": arch(72, 5, (1, 2, 4)),
    "k5_w72_123": arch(72, 5, (1, 2, 3)),
    "k3_w80_124": arch(80, 3, (1, 2, 4)),
    "k5_w96_111": arch(96, 5, (1, 1, 1)),
    "k5_w96_112": arch(96, 5, (1, 1, 2)),
    "k3_w128_112": arch(128, 3, (1, 1, 2)),
    "k5_w128_111": arch(128, 5, (1, 1, 1)),
}
TOY_FPS, TOY_FRAMES, TOY_TRAIN, TOY_VAL = 30.0, 64, 512, 64
SWEEP_STEPS, SWEEP_BATCH, SWEEP_LR, SWEEP_WARMUP = 300, 16, 5e-4, 30
VAL_STEPS = (50, 150, 300, 500, 700, 900)


def toy_phrase(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Audio (163, F) with beats, accents and an energy envelope; motion (25, F) coupled to it
    (phase per beat, momentum after accents, energy-scaled position, derivatives) plus parts the
    audio does not determine (amplitude, drift, curvature)."""
    t = np.arange(TOY_FRAMES) / TOY_FPS
    period, phi0 = 60.0 / rng.uniform(90, 150), rng.uniform()
    beats = t / period + phi0
    phase = beats % 1.0
    pulse = (1 + (np.floor(beats) % 4 == 0)) * np.exp(-phase * period / 0.06)
    env = 0.6 + 0.4 * np.sin(2 * np.pi * (t / rng.uniform(2, 6) + rng.uniform()))
    rms, cent = env * (0.5 + 0.5 * pulse), 0.5 + 0.3 * np.sin(2 * np.pi * t / rng.uniform(1.5, 5))
    bands = np.linspace(0, 1, 128)[:, None]
    mel = np.exp(-bands * rng.uniform(2, 6)) * rms + bands**2 * pulse * cent
    mel = mel + 0.1 * rng.standard_normal(mel.shape)
    chroma = rng.uniform(size=(int(beats.max() // 4) + 1, 12))[(beats // 4).astype(int)].T
    mfcc = np.cos(np.pi * np.arange(20)[:, None] * (np.arange(128) + 0.5) / 128) @ mel / 16
    audio = np.concatenate([mel, chroma, mfcc, rms[None], cent[None], pulse[None]])
    amp = rng.uniform(0.5, 1.5)
    pos = np.stack([amp * env * np.sin(2 * np.pi * phase), 0.5 * amp * np.cos(np.pi * beats),
                    0.02 * np.cumsum(rng.standard_normal(TOY_FRAMES))])  # fmt: skip
    vel = np.gradient(pos, 1 / TOY_FPS, axis=1)
    theta = 0.3 * np.sin(np.pi * beats)
    zero = np.zeros_like(theta)
    quat = np.stack([np.cos(theta / 2), zero, np.sin(theta / 2), zero])
    ang = np.stack([zero, np.gradient(theta, 1 / TOY_FPS), zero])
    momentum = np.convolve(pulse, np.exp(-np.arange(6) / 2.0))[:TOY_FRAMES]
    curv = np.sin(2 * np.pi * (t[None] / rng.uniform(1, 3, (3, 1)) + rng.uniform(size=(3, 1))))
    motion = np.concatenate([pos, vel, np.gradient(vel, 1 / TOY_FPS, axis=1), quat, ang,
                             cent[None], momentum[None], curv, 1 - rms[None], phase[None],
                             np.zeros((2, TOY_FRAMES))])  # fmt: skip
    return audio.astype(np.float32), motion.astype(np.float32)


def toy_corpus() -> list[torch.Tensor]:
    """(train audio, train motion, val audio, val motion), normalised with train statistics."""
    parts = []
    for n, seed in ((TOY_TRAIN, 0), (TOY_VAL, 1)):
        rng = np.random.default_rng(seed)
        pairs = [toy_phrase(rng) for _ in range(n)]
        parts += [np.stack([a for a, _ in pairs]), np.stack([m for _, m in pairs])]
    for i in (0, 1):  # audio, motion
        mean = parts[i].mean(axis=(0, 2), keepdims=True)
        std = parts[i].std(axis=(0, 2), keepdims=True) + 1e-3
        parts[i], parts[i + 2] = (parts[i] - mean) / std, (parts[i + 2] - mean) / std
    return [torch.from_numpy(p.astype(np.float32)) for p in parts]


def sweep_val_loss(model, diffusion, audio, motion) -> float:
    g = torch.Generator().manual_seed(123)
    model.eval()
    with torch.no_grad():
        losses = [
            diffusion.training_losses(model, motion, torch.full((motion.shape[0],), t),
                                      torch.randn(motion.shape, generator=g), audio).loss.item()
            for t in VAL_STEPS
        ]  # fmt: skip
    model.train()
    return float(np.mean(losses))


def sweep_train(config: UNetConfig, data: list[torch.Tensor], seed: int, steps: int) -> float:
    """AdamW with warmup, clipping and conditioning dropout; the final validation eps-MSE."""
    a_tr, m_tr, a_va, m_va = data
    torch.manual_seed(seed)
    model, diffusion = TemporalUNet(config), GaussianDiffusion(DiffusionConfig())
    opt = torch.optim.AdamW(model.parameters(), lr=SWEEP_LR, weight_decay=0.01)
    g = torch.Generator().manual_seed(seed)
    for step in range(steps):
        idx = torch.randint(0, m_tr.shape[0], (SWEEP_BATCH,), generator=g)
        drop = torch.rand(SWEEP_BATCH, generator=g) < 0.1
        audio = a_tr[idx].masked_fill(drop[:, None, None], 0.0)
        t = torch.randint(0, 1000, (SWEEP_BATCH,), generator=g)
        noise = torch.randn(m_tr[idx].shape, generator=g)
        for group in opt.param_groups:
            group["lr"] = SWEEP_LR * min(1.0, (step + 1) / SWEEP_WARMUP)
        loss = diffusion.training_losses(model, m_tr[idx], t, noise, audio).loss
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    return sweep_val_loss(model, diffusion, a_va, m_va)


def architecture_sweep(seed: int, steps: int) -> None:
    """One JSON line per variant: FLOPs and parameters at 256 frames, validation loss."""
    data = toy_corpus()
    for name, overrides in SWEEP.items():
        config = UNetConfig(audio_channels=AUDIO, **overrides)
        flops, params = ours_counts(TemporalUNet(config).eval(), 256)
        tick = time.perf_counter()
        loss = sweep_train(config, data, seed, steps)
        seconds = round(time.perf_counter() - tick, 1)
        line = dict(config=name, mflops_256=round(flops / 1e6, 1), params=params, seed=seed,
                    steps=steps)  # fmt: skip
        print(json.dumps(dict(kind="architecture", **line, val_loss=round(loss, 4),
                              train_s=seconds)), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
