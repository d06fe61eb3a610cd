"""Quality per FLOP of U-Net variants on a toy corpus (``bench_sampling.py --architecture``).

Each variant of ``SWEEP`` is trained for a few hundred steps on a toy audio-motion corpus and its
validation eps-MSE printed beside its FLOPs and parameters at 256 frames (docs/model.md, "Default
architecture"). Every line printed is one JSON object.

    python benchmarks/bench_architecture.py --seed S [--steps N]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from cc_motiongen.config import DiffusionConfig, UNetConfig
from cc_motiongen.device import capabilities
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.model.unet import TemporalUNet

AUDIO, MOTION = 163, 25


def ours_counts(model: torch.nn.Module, frames: int) -> tuple[int, int]:
    """(FLOPs of one sample-forward, parameters), FLOPs as 2 x MACs of convs/linears/attention."""
    x, audio = torch.zeros(1, MOTION, frames), torch.zeros(1, AUDIO, frames)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model(x, torch.zeros(1, dtype=torch.long), audio)
    return counter.get_total_flops(), sum(p.numel() for p in model.parameters())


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=SWEEP_STEPS, help="training steps")
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    torch.manual_seed(0)
    architecture_sweep(args.seed, args.steps)


if __name__ == "__main__":
    main()
