"""build_denoiser: the bare U-Net, or the AudioConditioner wired in front of it."""

from __future__ import annotations

import torch
from model_fixtures import AUDIO, small_unet_config

from cc_motiongen.model.denoiser import ConditionedDenoiser, build_denoiser
from cc_motiongen.model.unet import TemporalUNet


def test_build_denoiser_puts_the_conditioner_in_front_when_configured() -> None:
    assert isinstance(build_denoiser(small_unet_config()), TemporalUNet)
    model = build_denoiser(small_unet_config(conditioner="conv", conditioner_channels=16)).eval()
    assert isinstance(model, ConditionedDenoiser)
    assert model.unet.in_channels == 25 + 16
    x, t = torch.randn(2, 25, 20), torch.tensor([5, 50])
    with torch.no_grad():
        out = model(x, t, torch.randn(2, AUDIO, 20))
        assert out.shape == x.shape
        assert torch.equal(model(x, t, None), model(x, t, torch.zeros(2, AUDIO, 20)))
