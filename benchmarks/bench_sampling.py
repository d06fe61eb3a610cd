"""Sampling speed, like for like: our sampler and TemporalUNet against a diffusers baseline.

The baseline is what a user would assemble from diffusers: ``UNet1DModel`` (4.04 M parameters,
~619 MFLOP per sample-forward at 256 frames) with ``DDIMScheduler`` (or
``DPMSolverMultistepScheduler``, DPM-Solver++ 2M) and classifier-free guidance as two forwards
per step. Ours is configured to within 10 % of its FLOPs per forward (both counts printed). Both
run in one process, interleaved in turns of a few steps (``Lockstep``), because this machine has
bursts of slowdown; repeats give medians, and ``ratio = ours_s / baseline_s`` of the medians.
``overhead_fraction`` is the share of our sampling time spent outside denoiser forwards.

The comparisons, one JSON line each with ``device``, ``precision``,
``baseline_precision``, ``solver``, ``baseline_solver``:

* ``float32``: ours DDIM float32 vs diffusers DDIM float32, at ``--steps``;
* ``reduced``: ours in the fastest accurate native reduced precision vs diffusers autocast to the
  same precision (a ``skipped`` line with the reason where the device has none natively);
* ``solver``: our DPM-Solver++ 2M vs diffusers' DPM-Solver++ 2M at its equal-quality step count
  (``--solver-steps``, docs/inference.md), float32;
* ``end_to_end``: our default sampling (``sampling.solver`` at ``sampling.steps``, or
  ``--end-solver``/``--end-steps``) in the fastest accurate precision vs diffusers' DDIM at
  ``--steps`` float32.

    python benchmarks/bench_sampling.py             # the four comparisons
    python benchmarks/bench_sampling.py --scaling   # plus candidates (1,4,16,64) x frames
    python benchmarks/bench_sampling.py --device cuda   # the same on a GPU (benchmarks/gpu.sh)
    python benchmarks/bench_sampling.py --architecture   # quality per FLOP of U-Net variants

Every line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import time
from collections.abc import Iterator
from typing import NamedTuple

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from bench_architecture import SWEEP_STEPS, architecture_sweep, ours_counts
from cc_motiongen.config import DiffusionConfig, SamplingConfig, SanityConfig, UNetConfig
from cc_motiongen.device import DTYPES, autocast, capabilities, precision_context
from cc_motiongen.model.clamp import PhysicalClip, sanity_bounds
from cc_motiongen.model.diffusion import GaussianDiffusion, ddim_timesteps
from cc_motiongen.model.unet import TemporalUNet

MOTION, AUDIO = 25, 163
GUIDANCE = 2.5
ACCURACY_TOLERANCE = 0.02  # relative L2 distance to our float32 samples for an "accurate" mode
FAST_MODES = ("bfloat16", "float16")
LOCKSTEP = 5  # sampling steps per turn when ours and the baseline alternate
# DPM-Solver++ 2M steps whose quality is within DDIM-50's intervals on the bundled model
# (cc-motiongen evaluate, docs/inference.md "Solvers").
EQUAL_QUALITY_STEPS = 10
# Our model for the comparison: the default architecture (kernel 3, widths 128/128/256, 473
# MFLOP at 256 frames) widened to 144/144/288: 591 MFLOP, within 10 % of the baseline's 619.
COMPARISON = UNetConfig(audio_channels=AUDIO, base_channels=144)


class Setting(NamedTuple):
    """One side-by-side: our solver, steps and precision against the baseline's."""

    solver: str
    steps: int
    precision: str
    baseline_solver: str
    baseline_steps: int
    baseline_precision: str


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


def baseline_scheduler(solver: str, steps: int):
    """diffusers' scheduler for ``solver`` on our schedule and our timesteps."""
    from diffusers import DDIMScheduler, DPMSolverMultistepScheduler

    common = dict(num_train_timesteps=1000, beta_schedule="squaredcos_cap_v2")
    if solver == "ddim":
        scheduler = DDIMScheduler(**common, clip_sample=False, set_alpha_to_one=True)
        scheduler.set_timesteps(steps)
        return scheduler
    scheduler = DPMSolverMultistepScheduler(**common, algorithm_type="dpmsolver++", solver_order=2)
    scheduler.set_timesteps(
        timesteps=ddim_timesteps(1000, steps, DiffusionConfig().timestep_spacing)
    )
    return scheduler


def baseline_steps(
    unet, audio: torch.Tensor, seeds: list[int], setting: Setting
) -> Iterator[float]:
    """The baseline as a diffusers user writes it: two forwards per step, no_grad, autocast to
    ``baseline_precision`` (none for float32).

    A generator that runs one sampling step per ``next()`` and yields its seconds (the set-up is
    counted in the first step), so that it can advance in lockstep with our sampler.
    """
    from diffusers.utils.torch_utils import randn_tensor

    tick = time.perf_counter()
    scheduler = baseline_scheduler(setting.baseline_solver, setting.baseline_steps)
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    x = randn_tensor((len(seeds), MOTION, audio.shape[-1]), generator=gens).to(audio.device)
    audio = audio.expand(len(seeds), -1, -1)
    zeros = torch.zeros_like(audio)
    cast = autocast(DTYPES[setting.baseline_precision], audio.device.type)
    for t in scheduler.timesteps:
        with torch.no_grad():
            with cast:
                cond = unet(torch.cat([x, audio], dim=1), t).sample
                uncond = unet(torch.cat([x, zeros], dim=1), t).sample
            eps = uncond.float() + GUIDANCE * (cond.float() - uncond.float())
            x = scheduler.step(eps, t, x).prev_sample
        sync(x.device)
        yield time.perf_counter() - tick
        tick = time.perf_counter()


def sync(device: torch.device) -> None:
    """Wait for the GPU's queued work, so that wall time is compute time."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class Lockstep(torch.nn.Module):
    """Our denoiser, timed; before every ``LOCKSTEP``-th forward the baseline advances as many
    steps times ``per_turn`` (when a partner is set), so both samplers progress together and a
    burst of machine slowdown hits both alike instead of whichever run it falls in. (Alternating
    every single step would make each side start every step with the other's weights in the
    caches, which costs our one batched forward per step more than the baseline's two.)"""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model
        self.partner: Iterator[float] | None = None
        self.per_turn = LOCKSTEP
        self.forward_s = self.partner_s = 0.0
        self.calls = 0

    def forward(self, *args: torch.Tensor | None) -> torch.Tensor:
        if self.partner is not None and self.calls % LOCKSTEP == 0:
            # the baseline sets its own precision; our autocast is not its
            with torch.inference_mode(False), torch.no_grad(), torch.autocast("cpu", enabled=False):
                self.partner_s += sum(itertools.islice(self.partner, self.per_turn))
        self.calls += 1
        tick = time.perf_counter()
        out = self.model(*args)
        sync(out.device)
        self.forward_s += time.perf_counter() - tick
        return out


def ours_sample(model, diffusion, clip, audio, seeds, steps, precision, solver) -> torch.Tensor:
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    return diffusion.sample(
        model, (len(seeds), MOTION, audio.shape[-1]), audio=audio, generators=gens, steps=steps,
        eta=0.0, guidance_scale=GUIDANCE, clip=clip, precision=DTYPES[precision], solver=solver,
    )  # fmt: skip


def model_counts(ours: torch.nn.Module, baseline: torch.nn.Module, frames: int) -> dict:
    x, audio = torch.zeros(1, MOTION + AUDIO, frames), torch.zeros(1)
    ours_flops, ours_params = ours_counts(ours, frames)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        baseline(x, audio)
    base_flops = counter.get_total_flops()
    return dict(
        ours_flops=ours_flops, baseline_flops=base_flops, ours_params=ours_params,
        baseline_params=sum(p.numel() for p in baseline.parameters()),
        flops_ratio=round(ours_flops / base_flops, 4),
    )  # fmt: skip


class Run(NamedTuple):
    ours_s: float  # our sampler, wall seconds (baseline steps excluded)
    baseline_s: float  # the baseline run in lockstep with it (0 without one)
    overhead_fraction: float  # share of ours_s outside denoiser forwards
    samples: torch.Tensor


class Bench:
    """Our model, the baseline and fixed inputs for one (candidates, frames) setting."""

    def __init__(self, ours, baseline, candidates: int, frames: int, device: str) -> None:
        self.device = torch.device(device)
        self.lockstep = Lockstep(ours.to(self.device))
        self.baseline = baseline.to(self.device)
        self.diffusion = GaussianDiffusion(DiffusionConfig()).to(self.device)
        self.clip = PhysicalClip(np.zeros(MOTION), np.ones(MOTION), *sanity_bounds(SanityConfig()))
        audio = torch.randn(1, AUDIO, frames, generator=torch.Generator().manual_seed(0))
        self.audio = audio.to(self.device)
        self.seeds = list(range(candidates))

    def run(self, setting: Setting, with_baseline: bool = True) -> Run:
        lock = self.lockstep
        lock.forward_s = lock.partner_s = 0.0
        lock.calls, lock.partner = 0, None
        lock.per_turn = max(1, round(LOCKSTEP * setting.baseline_steps / setting.steps))
        if with_baseline:  # (the iterator is drained below; its last step ends there)
            lock.partner = baseline_steps(self.baseline, self.audio, self.seeds, setting)
        tick = time.perf_counter()
        x = ours_sample(lock, self.diffusion, self.clip, self.audio, self.seeds, setting.steps,
                        setting.precision, setting.solver)  # fmt: skip
        sync(self.device)
        ours_s = time.perf_counter() - tick - lock.partner_s
        if lock.partner is not None:
            lock.partner_s += sum(lock.partner)  # what is left of the baseline's steps
        return Run(ours_s, lock.partner_s, 1.0 - lock.forward_s / ours_s, x)


def forward_seconds(bench: Bench, precision: str, calls: int = 3) -> float:
    """Median seconds of one guided forward (batch 2N) of our model, after a warm-up call."""
    n, frames = len(bench.seeds), bench.audio.shape[-1]
    x = torch.zeros(2 * n, MOTION, frames, device=bench.device)
    t = torch.full((2 * n,), 500, device=bench.device)
    audio = bench.audio.expand(2 * n, -1, -1)
    times = []
    with torch.inference_mode(), precision_context(DTYPES[precision], x):
        for _ in range(calls + 1):
            tick = time.perf_counter()
            bench.lockstep.model(x, t, audio)
            sync(bench.device)
            times.append(time.perf_counter() - tick)
    return statistics.median(times[1:])


def fastest_accurate_mode(bench: Bench, steps: int) -> tuple[str | None, dict[str, object]]:
    """The quickest reduced precision (by forward time) whose samples stay within the tolerance
    of our float32 samples (relative L2 distance); the reason per mode where none is native."""
    reference = bench.run(Setting("ddim", steps, "float32", "ddim", steps, "float32"), False)
    caps = capabilities(bench.device.type)
    found: dict[str, object] = {}
    for mode in FAST_MODES:
        if not caps.supports(mode):
            found[mode] = dict(skipped=caps.reasons.get(mode, "not native on this device"))
            continue
        samples = bench.run(Setting("ddim", steps, mode, "ddim", steps, mode), False).samples
        distance = ((samples - reference.samples).norm() / reference.samples.norm()).item()
        found[mode] = dict(relative_l2=round(distance, 5),
                           forward_s=round(forward_seconds(bench, mode), 4))  # fmt: skip
    timed = {m: v for m, v in found.items() if isinstance(v, dict) and "forward_s" in v}
    accurate = [m for m, v in timed.items() if v["relative_l2"] < ACCURACY_TOLERANCE]
    return min(accurate, key=lambda m: timed[m]["forward_s"], default=None), found


def compare(bench: Bench, settings: list[Setting], repeats: int) -> dict[Setting, dict]:
    """Repeats of each setting in lockstep with its baseline run; medians per setting."""
    runs: dict[Setting, list[Run]] = {s: [] for s in settings}
    for setting in settings:  # warm-up: oneDNN builds its kernels per shape and dtype
        bench.run(setting)
    for _ in range(repeats):
        for setting in settings:
            runs[setting].append(bench.run(setting))
    lines = {}
    for setting, done in runs.items():
        ours_s = statistics.median(r.ours_s for r in done)
        base_s = statistics.median(r.baseline_s for r in done)
        lines[setting] = dict(
            ours_s=round(ours_s, 4), baseline_s=round(base_s, 4), ratio=round(ours_s / base_s, 4),
            overhead_fraction=round(statistics.median(r.overhead_fraction for r in done), 5),
        )  # fmt: skip
    return lines


def comparisons(args: argparse.Namespace, fast: str | None) -> dict[str, Setting | str]:
    """The four like-for-like lines; a string is the reason a comparison is skipped."""
    best = fast or "float32"
    return {
        "float32": Setting("ddim", args.steps, "float32", "ddim", args.steps, "float32"),
        "reduced": Setting("ddim", args.steps, fast, "ddim", args.steps, fast)
        if fast
        else "no reduced precision is native and accurate on this device (see fast_modes)",
        "solver": Setting(
            "dpmpp_2m", args.solver_steps, "float32", "dpmpp_2m", args.solver_steps, "float32"
        ),
        "end_to_end": Setting(args.end_solver, args.end_steps, best, "ddim", args.steps, "float32"),
    }


def describe(setting: Setting) -> dict[str, object]:
    return dict(mode=setting.precision, **setting._asdict())


def main() -> None:
    args = parse_args()
    device = capabilities(torch.device(args.device).type).describe()
    print(json.dumps({"kind": "device", "device": device}))
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.architecture:
        return architecture_sweep(args.seed, args.sweep_steps)
    ours, baseline = TemporalUNet(COMPARISON).eval(), baseline_unet()
    counts = model_counts(ours, baseline, args.frames)
    print(json.dumps(dict(kind="models", device=device, frames=args.frames, threads=args.threads,
                          **counts)))  # fmt: skip
    bench = Bench(ours, baseline, args.candidates, args.frames, args.device)
    fast, accuracy = fastest_accurate_mode(bench, args.steps)
    float32_s = round(forward_seconds(bench, "float32"), 4)
    print(json.dumps(dict(kind="fast_modes", device=device, tolerance=ACCURACY_TOLERANCE,
                          fastest=fast, float32_forward_s=float32_s, **accuracy)))  # fmt: skip
    wanted = comparisons(args, fast)
    settings = [s for s in wanted.values() if isinstance(s, Setting)]
    done = compare(bench, settings, args.repeats)
    flops = dict(ours_flops=counts["ours_flops"], baseline_flops=counts["baseline_flops"])
    common = dict(kind="comparison", device=device, candidates=args.candidates,
                  frames=args.frames, guidance=GUIDANCE, repeats=args.repeats, **flops)  # fmt: skip
    for name, setting in wanted.items():
        if isinstance(setting, Setting):
            line = dict(comparison=name, **describe(setting), **done[setting])
        else:
            line = dict(comparison=name, skipped=setting, precision=None, solver="ddim",
                        baseline_precision=None, baseline_solver="ddim")  # fmt: skip
        print(json.dumps({**common, **line}), flush=True)
    if args.scaling:
        modes = ["float32"] + ([fast] if fast else [])
        scaling(ours, baseline, modes, args.steps, max(1, args.repeats // 2), args.device)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--steps", type=int, default=50, help="DDIM steps of the baselines")
    parser.add_argument("--solver-steps", type=int, default=EQUAL_QUALITY_STEPS,
                        help="DPM-Solver++ 2M steps of the solver comparison")  # fmt: skip
    default = SamplingConfig()
    parser.add_argument("--end-solver", default=default.solver, help="ours end to end")
    parser.add_argument("--end-steps", type=int, default=default.steps, help="ours end to end")
    parser.add_argument("--frames", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--scaling", action="store_true", help="add candidates x frames table")
    parser.add_argument("--architecture", action="store_true", help="quality-per-FLOP sweep only")
    parser.add_argument("--seed", type=int, default=0, help="seed of the architecture sweep")
    parser.add_argument("--sweep-steps", type=int, default=SWEEP_STEPS, help="training steps")
    return parser.parse_args()


def scaling(ours, baseline, modes: list[str], steps: int, repeats: int, device: str) -> None:
    """DDIM at ``steps``, each mode against the baseline in the same precision."""
    describe_device = capabilities(torch.device(device).type).describe()
    for frames in (128, 256, 512):
        counts = model_counts(ours.cpu(), baseline.cpu(), frames)
        flops = dict(ours_flops=counts["ours_flops"], baseline_flops=counts["baseline_flops"])
        for candidates in (1, 4, 16, 64):
            bench = Bench(ours, baseline, candidates, frames, device)
            settings = [Setting("ddim", steps, m, "ddim", steps, m) for m in modes]
            for setting, line in compare(bench, settings, repeats).items():
                print(json.dumps(dict(kind="scaling", device=describe_device, candidates=candidates,
                                      frames=frames, **describe(setting), **line, **flops)),
                      flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
