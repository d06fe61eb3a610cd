"""The x0 clamp: physical clipping, the sanity bounds per channel group, and x0_clamp built from
the diffusion and sanity sections (diffusion.clip_value bounds the samples; unset, max_abs)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import generators

from cc_motiongen.config import DiffusionConfig, SanityConfig
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import ConfigError
from cc_motiongen.model.clamp import CLIP_MARGIN, PhysicalClip, sanity_bounds, x0_clamp
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.types import MotionDim

_BOUNDED = {*range(MotionDim.CHANNELS)[MotionDim.QUATERNION], MotionDim.PHASE}
FREE = [c for c in range(MotionDim.CHANNELS) if c not in _BOUNDED]  # bounded by max_abs only


def test_physical_clip_equals_denormalise_clamp_renormalise() -> None:
    g = torch.Generator().manual_seed(8)
    mean, std = torch.randn(25, generator=g), torch.rand(25, generator=g) + 0.1
    low, high = sanity_bounds(SanityConfig(max_abs=3.0))
    x0 = 20 * torch.randn(4, 25, 16, generator=g)
    mean_, std_ = mean[:, None], std[:, None]
    low_, high_ = torch.as_tensor(low)[:, None], torch.as_tensor(high)[:, None]
    literal = (torch.clamp(x0 * std_ + mean_, low_, high_) - mean_) / std_
    clipped = PhysicalClip(mean.numpy(), std.numpy(), low, high)(x0)
    torch.testing.assert_close(clipped, literal, rtol=1e-5, atol=1e-5)
    inside = torch.zeros(1, 25, 4) + ((0.5 - mean) / std)[None, :, None]  # physical 0.5
    assert torch.equal(PhysicalClip(mean, std, low, high)(inside), inside)


def test_sanity_bounds_per_channel_group() -> None:
    low, high = sanity_bounds(SanityConfig(max_abs=50.0, quat_norm_tol=0.05, phase_tol=0.05))
    assert high[MotionDim.POSITION].tolist() == [50.0] * 3
    np.testing.assert_allclose(high[MotionDim.QUATERNION], 1.05)
    np.testing.assert_allclose(low[MotionDim.QUATERNION], -1.05)
    assert (low[MotionDim.PHASE], high[MotionDim.PHASE]) == pytest.approx((-0.05, 1.05))
    tighter, _ = sanity_bounds(SanityConfig(), max_abs=10.0)
    assert tighter[0] == -10.0


def normalizer(seed: int = 9) -> Normalizer:
    rng = np.random.default_rng(seed)
    mean, std = rng.normal(0, 0.5, 25), rng.uniform(0.2, 2.0, 25)
    return Normalizer(mean, std, np.zeros(4), np.ones(4))


def wild_samples(diffusion: DiffusionConfig, sanity: SanityConfig, sign: float) -> np.ndarray:
    """Physical samples of an x0 model that always predicts far outside every bound."""
    norm = normalizer()
    clip = x0_clamp(diffusion, sanity, norm)
    wild = lambda x, t, audio, context: sign * 1e3 * torch.ones_like(x)  # noqa: E731
    x = GaussianDiffusion(diffusion).sample(
        wild, (2, 25, 8), audio=None, generators=generators([0, 1]), steps=3, eta=0.0,
        guidance_scale=1.0, clip=clip,
    )  # fmt: skip
    return norm.denormalize_motion(x).numpy()


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_diffusion_clip_value_bounds_the_samples(sign: float) -> None:
    diffusion = DiffusionConfig(timesteps=100, prediction="x0", clip_value=2.5)
    motion = wild_samples(diffusion, SanityConfig(max_abs=19.0), sign)
    free = np.abs(motion[:, FREE])
    assert free.max() <= 2.5
    np.testing.assert_allclose(free, 2.5 * (1 - CLIP_MARGIN), rtol=1e-5)


def test_without_clip_value_the_clamp_is_the_sanity_bound() -> None:
    diffusion = DiffusionConfig(timesteps=100, prediction="x0")
    motion = wild_samples(diffusion, SanityConfig(max_abs=7.0, phase_tol=0.02), 1.0)
    np.testing.assert_allclose(motion[:, FREE], 7.0 * (1 - CLIP_MARGIN), rtol=1e-5)
    np.testing.assert_allclose(motion[:, MotionDim.PHASE], 1.02 * (1 - CLIP_MARGIN), rtol=1e-5)


def test_clip_x0_off_builds_no_clamp() -> None:
    assert x0_clamp(DiffusionConfig(clip_x0=False), SanityConfig(), normalizer()) is None


def test_a_clip_value_outside_the_sanity_bound_is_refused() -> None:
    with pytest.raises(ConfigError, match="diffusion.clip_value") as err:
        x0_clamp(DiffusionConfig(clip_value=30.0), SanityConfig(max_abs=19.0), normalizer())
    assert "sanity.max_abs (19.0)" in str(err.value)
