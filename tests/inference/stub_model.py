"""A stubbed denoiser that returns known candidates, and the bank of candidates it returns.

The stub is an x0-predicting "denoiser" that hands out the rows of a bank of physical motions in
order: each sampling run (detected by the step counter restarting at the top) takes the next
rows. With the real GaussianDiffusion, eta = 0 and an identity normaliser, DDIM's last step
returns the predicted x0, so candidate k is bank row k, drawn with seed ``seed + k``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from inference_fixtures import FPS, SANITY, condition, good_motion

from cc_motiongen.config import (
    DiffusionConfig,
    RefineConfig,
    SamplingConfig,
    UNetConfig,
    load_settings,
)
from cc_motiongen.contract import time_derivative
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.output.folder import write_generation
from cc_motiongen.output.record import GenerationInfo, InputRecord
from cc_motiongen.types import MotionDim

SETTINGS = load_settings()
FRAMES = 120


def shifted_accents(frames: int, seed: int) -> np.ndarray:
    """Passes every check; momentum dips ``frames`` late, so the score falls as it grows."""
    m = good_motion(FRAMES, seed)
    m[:, MotionDim.MOMENTUM] = np.roll(m[:, MotionDim.MOMENTUM], frames)
    return m


def incoherent_velocity(factor: float, seed: int) -> np.ndarray:
    """Fails velocity and acceleration coherence, by more as ``factor`` grows."""
    m = good_motion(FRAMES, seed)
    m[:, MotionDim.VELOCITY] *= factor
    return m


def jerky(seed: int) -> np.ndarray:
    """Fails jerk_max and jerk_percentile (coherent derivatives of a noisy path)."""
    m = good_motion(FRAMES, seed).astype(np.float64)
    m[:, MotionDim.POSITION] += np.random.default_rng(seed).normal(0, 0.02, (FRAMES, 3))
    m[:, MotionDim.VELOCITY] = time_derivative(m[:, MotionDim.POSITION], FPS)
    m[:, MotionDim.ACCELERATION] = time_derivative(m[:, MotionDim.VELOCITY], FPS)
    return m.astype(np.float32)


def phase_glitch(seed: int) -> np.ndarray:
    """Fails phase_monotonic only (a short backward step)."""
    m = good_motion(FRAMES, seed)
    m[35:39, MotionDim.PHASE] -= 0.1
    return m


def non_finite(seed: int) -> np.ndarray:
    m = good_motion(FRAMES, seed)
    m[5, 0] = np.nan
    return m


# Bank row -> how it was built. Expected rank: passing by score (less accent shift first), then
# failing least-bad first: one failed check < two checks barely over < two far over < NaN.
BANK = [
    incoherent_velocity(1.5, 0),  # 0: fails 2 checks, excess ~11
    shifted_accents(4, 1),  # 1: passes, 3rd best
    jerky(2),  # 2: fails 2 checks, excess ~7
    shifted_accents(0, 3),  # 3: passes, best
    non_finite(4),  # 4: worst
    shifted_accents(6, 5),  # 5: passes, 4th
    phase_glitch(6),  # 6: fails 1 check
    shifted_accents(2, 7),  # 7: passes, 2nd
]
EXPECTED_ORDER = [3, 7, 1, 5, 6, 2, 0, 4]


class BankDenoiser(torch.nn.Module):
    """Predicts x0 = the next unused bank rows, one per sample of a sampling run."""

    def __init__(self, bank: list[np.ndarray]) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(torch.zeros(1))  # gives the sampler a device
        self.bank = torch.as_tensor(np.stack(bank).transpose(0, 2, 1).copy())  # (K, 25, F)
        self.taken, self.rows, self.last_t = 0, torch.zeros(0, dtype=torch.long), None
        self.audio_seen: list[torch.Tensor] = []

    def forward(self, x, t, audio=None, context=None):
        step = int(t[0])
        if self.last_t is None or step >= self.last_t:  # a new run starts at the top step
            self.rows = torch.arange(self.taken, self.taken + x.shape[0]) % len(self.bank)
            self.taken += x.shape[0]
            self.audio_seen.append(audio.clone())
        self.last_t = step
        return self.bank[self.rows].to(x.dtype)


def identity_normalizer() -> Normalizer:
    return Normalizer(np.zeros(25), np.ones(25), np.zeros(163), np.ones(163))


def make_sampler(
    bank: list[np.ndarray], refine: bool = False, refine_when: str = "failing", **sampling: object
) -> SpeculativeSampler:
    # The bank's rows are fixed x0 predictions whose ranking the tests pin: drawn without the
    # contract projection, which would make the incoherent and glitched rows pass.
    defaults = {"num_candidates": 8, "steps": 3, "guidance_scale": 1.0, "return_all": True}
    cfg = SamplingConfig(**{**defaults, "project_x0": False, **sampling})
    diffusion = GaussianDiffusion(DiffusionConfig(timesteps=10, prediction="x0"))
    return SpeculativeSampler(
        BankDenoiser(bank),
        diffusion,
        identity_normalizer(),
        fps=FPS,
        unet=UNetConfig(),
        sampling=cfg,
        sanity=SANITY,
        musicality=SETTINGS.musicality,
        refine=RefineConfig(enabled=refine, when=refine_when),
    )


def stub_generation(out: Path, refine: bool = True) -> Path:
    """A generation folder of the bank (every candidate kept), written by the real writer."""
    cond = condition()
    # refine.when "always": the passing top candidate is refined too, so the folder carries a
    # kept refinement record (the default "failing" would return it as drawn)
    result = make_sampler(BANK, refine=refine, refine_when="always").generate(cond, FRAMES)
    return write_generation(
        out, result, cond, store_all=True, info=GenerationInfo(InputRecord(features="x"))
    )
