"""Classifier-free guidance: the limits w = 1 and w = 0, one batched [cond, uncond] forward, the
candidate expansion of the condition, autocast around the forward only, and a scale per channel
(the style channels' own)."""

from __future__ import annotations

import pytest
import torch
from model_fixtures import AUDIO

from cc_motiongen.config import SamplingConfig
from cc_motiongen.errors import ShapeError
from cc_motiongen.model.guidance import Guidance, expand_batch, sampling_scales
from cc_motiongen.types import MotionDim
from diffusion_reference import guided_prediction


class Recorder:
    """A denoiser that records what it was called with and returns ``x + mean(audio)``."""

    def __init__(self) -> None:
        self.calls: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, object]] = []

    def __call__(self, x, t, audio, context):
        self.calls.append((x, t, audio, context))
        return x if audio is None else x + audio.mean(dim=1, keepdim=True)


def test_guidance_one_is_conditional_and_zero_is_unconditional(unet) -> None:
    g = torch.Generator().manual_seed(5)
    x = torch.randn(4, 25, 32, generator=g)
    audio = torch.randn(4, AUDIO, 32, generator=g)
    t = torch.full((4,), 40)
    with torch.inference_mode():
        cond, uncond = unet(x, t, audio), unet(x, t, None)
    assert torch.equal(guided_prediction(unet, x, 40, audio, 1.0), cond)
    assert torch.equal(guided_prediction(unet, x, 40, audio, 0.0), uncond)
    mixed = guided_prediction(unet, x, 40, audio, 3.0)
    torch.testing.assert_close(mixed, uncond + 3.0 * (cond - uncond), rtol=1e-5, atol=1e-5)


def test_guided_call_is_one_batched_forward_over_cond_then_uncond() -> None:
    model, x = Recorder(), torch.randn(3, 25, 8)
    audio, context = torch.randn(1, AUDIO, 8), torch.randn(1, 6)
    out = Guidance(model, audio, context, 2.0, n=3)(x, 17)
    assert len(model.calls) == 1
    x_in, t_in, audio_in, context_in = model.calls[0]
    assert x_in.shape == (6, 25, 8) and torch.equal(x_in[:3], x_in[3:])
    assert t_in.tolist() == [17] * 6 and t_in.dtype == torch.long
    assert torch.equal(audio_in[:3], audio.expand(3, -1, -1)) and not audio_in[3:].any()
    assert torch.equal(context_in[:3], context_in[3:])
    shift = audio.mean(dim=1, keepdim=True)
    torch.testing.assert_close(out, x + 2.0 * shift)  # uncond + 2 (cond - uncond)


def test_scale_one_or_no_audio_is_one_plain_forward() -> None:
    for audio, scale in ((torch.randn(1, AUDIO, 8), 1.0), (None, 3.0)):
        model = Recorder()
        Guidance(model, audio, None, scale, n=2)(torch.randn(2, 25, 8), 5)
        assert [c[0].shape[0] for c in model.calls] == [2]


def test_autocast_wraps_the_forward_and_the_result_is_float32() -> None:
    seen: list[torch.dtype] = []

    def model(x, t, audio, context):
        out = torch.nn.functional.linear(x, torch.eye(x.shape[-1]))  # autocast runs it in bf16
        seen.append(out.dtype)
        return out

    autocast = torch.autocast("cpu", dtype=torch.bfloat16)
    out = Guidance(model, None, None, 1.0, n=1, autocast=autocast)(torch.randn(1, 25, 8), 0)
    assert seen == [torch.bfloat16] and out.dtype == torch.float32


def test_a_condition_batch_is_one_or_the_candidate_count() -> None:
    assert expand_batch(torch.zeros(1, 4, 8), 3, "audio").shape == (3, 4, 8)
    with pytest.raises(ShapeError, match="audio batch must be 1 or the candidate count"):
        expand_batch(torch.zeros(2, 4, 8), 3, "audio")


def test_a_scale_per_channel_guides_each_channel_by_its_own() -> None:
    model, x = Recorder(), torch.randn(2, 25, 8)
    audio = torch.randn(1, AUDIO, 8)
    scale = torch.linspace(0.0, 4.0, 25)
    out = Guidance(model, audio, None, scale, n=2)(x, 3)
    shift = audio.mean(dim=1, keepdim=True)  # cond - uncond of the recorder, every channel
    torch.testing.assert_close(out, x + scale.view(1, 25, 1) * shift)
    assert len(model.calls) == 1  # still one batched forward
    ones = Recorder()
    Guidance(ones, audio, None, torch.ones(25), n=2)(x, 3)
    assert [c[0].shape[0] for c in ones.calls] == [2]  # all ones: one plain forward
    with pytest.raises(ShapeError, match="one guidance scale per channel"):
        Guidance(Recorder(), audio, None, torch.full((24,), 2.0), n=2)(x, 3)


def test_the_style_channels_are_guided_at_most_at_their_cap() -> None:
    scale = sampling_scales(SamplingConfig(guidance_scale=2.5, style_guidance_scale=1.0))
    assert isinstance(scale, torch.Tensor) and scale.shape == (MotionDim.CHANNELS,)
    style = list(MotionDim.STYLE)
    assert scale[style].tolist() == [1.0, 1.0, 1.0]
    assert style == [MotionDim.TENSION, MotionDim.MOMENTUM, MotionDim.STABILITY]
    rest = [c for c in range(MotionDim.CHANNELS) if c not in style]
    assert (scale[rest] == 2.5).all()
    assert sampling_scales(SamplingConfig(guidance_scale=3.0, style_guidance_scale=3.0)) == 3.0
    # a cap: guidance 0 is the unconditional model and 1 the conditional one on every channel
    assert sampling_scales(SamplingConfig(guidance_scale=0.0, style_guidance_scale=1.0)) == 0.0
    assert sampling_scales(SamplingConfig(guidance_scale=1.0, style_guidance_scale=1.0)) == 1.0
    half = sampling_scales(SamplingConfig(guidance_scale=0.5, style_guidance_scale=1.0))
    assert half == 0.5
