"""The reduced-precision inference path: samples stay close to float32 ones."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import AUDIO, generators

from cc_motiongen.config import DiffusionConfig, SanityConfig
from cc_motiongen.device import DTYPES, capabilities, precision_context
from cc_motiongen.model.clamp import PhysicalClip, sanity_bounds
from cc_motiongen.model.diffusion import GaussianDiffusion

# relative L2 distance to the float32 samples (measured: bf16 ~0.4 %, fp16 ~0.05 %)
TOLERANCE = {"bfloat16": 0.02, "float16": 0.005}


def sample(unet, precision: str) -> torch.Tensor:
    d = GaussianDiffusion(DiffusionConfig())
    audio = torch.randn(1, AUDIO, 64, generator=torch.Generator().manual_seed(0))
    clip = PhysicalClip(np.zeros(25), np.ones(25), *sanity_bounds(SanityConfig()))
    return d.sample(
        unet, (4, 25, 64), audio=audio, generators=generators(range(4)), steps=20, eta=0.0,
        guidance_scale=2.5, clip=clip, precision=DTYPES[precision],
    )  # fmt: skip


@pytest.mark.parametrize("precision", ["bfloat16", "float16"])
def test_reduced_precision_samples_stay_close_to_float32(unet, precision: str) -> None:
    if not capabilities("cpu").supports(precision):
        pytest.skip(capabilities("cpu").reasons[precision])
    reference, reduced = sample(unet, "float32"), sample(unet, precision)
    assert reduced.dtype == torch.float32  # the sampler's own arithmetic stays float32
    distance = ((reduced - reference).norm() / reference.norm()).item()
    assert 0 < distance < TOLERANCE[precision]


def test_float32_precision_switches_an_outer_autocast_off(unet) -> None:
    x, t = torch.randn(2, 25, 32), torch.tensor([10, 20])
    with torch.no_grad():
        reference = unet(x, t, None)
        with torch.autocast("cpu", dtype=torch.bfloat16), precision_context(torch.float32, x):
            assert torch.equal(unet(x, t, None), reference)


def test_no_precision_leaves_the_callers_autocast_on(unet) -> None:
    x = torch.randn(8, 8)
    with torch.autocast("cpu", dtype=torch.bfloat16), precision_context(None, x):
        assert (x @ x).dtype == torch.bfloat16
