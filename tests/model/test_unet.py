"""TemporalUNet: any length, the unconditional path, head checks, gradients, context, shapes."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from model_fixtures import AUDIO, module_level_imports, roots, small_unet_config

import cc_motiongen.model.unet as unet_module
from cc_motiongen.config import UNetConfig, load_settings
from cc_motiongen.errors import ConfigError
from cc_motiongen.model.layers import to_internal
from cc_motiongen.model.unet import (
    SkipStack,
    TemporalAttention,
    TemporalUNet,
    sinusoidal_embedding,
)
from tiny_model import TINY_UNET

# the tiny denoiser's widths; each test picks its own levels
TINY = {k: v for k, v in TINY_UNET.items() if k not in ("channel_mults", "attention_levels")}


def forward(model: torch.nn.Module, frames: int, batch: int = 2, seed: int = 0, **kwargs):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch, 25, frames, generator=g)
    audio = torch.randn(batch, AUDIO, frames, generator=g)
    t = torch.randint(0, 1000, (batch,), generator=g)
    with torch.no_grad():
        return x, model(x, t, audio, **kwargs)


def test_every_length_from_16_to_70_returns_the_input_shape() -> None:
    torch.manual_seed(0)
    model = TemporalUNet(small_unet_config(channel_mults=(1, 2, 2), attention_levels=(2,), **TINY))
    for frames in range(16, 71):
        x, out = forward(model.eval(), frames, batch=1)
        assert out.shape == x.shape, frames
        assert torch.isfinite(out).all()


def test_a_first_level_wider_than_the_base_works() -> None:
    model = TemporalUNet(small_unet_config(channel_mults=(2, 3), attention_levels=(), **TINY))
    x, out = forward(model.eval(), 33)
    assert out.shape == x.shape


@pytest.mark.parametrize("frames", [255, 1023, 4096])
def test_long_and_odd_lengths_run(frames: int) -> None:
    torch.manual_seed(0)
    model = TemporalUNet(small_unet_config(channel_mults=(1, 2, 2), attention_levels=(2,), **TINY))
    x, out = forward(model.eval(), frames, batch=1)
    assert out.shape == x.shape and torch.isfinite(out).all()


def test_unconditional_path_equals_explicit_zeros(unet) -> None:
    x = torch.randn(3, 25, 40)
    t = torch.tensor([1, 500, 999])
    with torch.no_grad():
        assert torch.equal(unet(x, t, None), unet(x, t, torch.zeros(3, AUDIO, 40)))
        assert not torch.equal(unet(x, t, None), unet(x, t, torch.ones(3, AUDIO, 40)))


def test_input_width_is_motion_plus_audio() -> None:
    model = TemporalUNet(small_unet_config(audio_channels=163))
    assert model.in_channels == 25 + 163
    assert model.input_proj.in_channels == 188


def test_bad_head_count_fails_in_config_with_level_width_and_heads() -> None:
    with pytest.raises(ConfigError, match=r"attention_heads=3 does not divide the width 64 at "
                                          r"attention level 1"):  # fmt: skip
        load_settings(unet={"base_channels": 32, "channel_mults": [1, 2], "attention_levels": [1],
                            "attention_heads": 3})  # fmt: skip


def test_bad_head_count_fails_again_at_construction() -> None:
    valid = small_unet_config()
    unchecked = UNetConfig.model_construct(**{**valid.model_dump(), "attention_heads": 5})
    with pytest.raises(ValueError, match=r"level 1: unet.attention_heads=5 does not divide the "
                                         r"width 64"):  # fmt: skip
        TemporalUNet(unchecked)


def test_every_parameter_gets_a_gradient_after_one_optimizer_step() -> None:
    torch.manual_seed(0)
    model = TemporalUNet(small_unet_config(context_dim=8, dropout=0.1))
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    x, audio = torch.randn(4, 25, 24), torch.randn(4, AUDIO, 24)
    out = model(x, torch.tensor([3, 30, 300, 900]), audio, torch.randn(4, 8))
    (out - x).square().mean().backward()
    opt.step()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
        assert not torch.equal(p.detach(), before[name]), name


def test_context_embedding_changes_the_output() -> None:
    torch.manual_seed(0)
    model = TemporalUNet(small_unet_config(context_dim=8)).eval()
    x, t, audio = torch.randn(2, 25, 32), torch.tensor([10, 600]), torch.randn(2, AUDIO, 32)
    with torch.no_grad():
        zeros = model(x, t, audio, torch.zeros(2, 8))
        assert torch.equal(model(x, t, audio, None), zeros)  # no context = zero context
        assert (model(x, t, audio, torch.randn(2, 8)) - zeros).abs().max() > 1e-3


@pytest.mark.parametrize(
    ("x", "t", "audio", "context", "message"),
    [
        ((2, 24, 32), (2,), (2, AUDIO, 32), None, r"x must be \(B, 25, T\)"),
        ((2, 25, 32), (3,), (2, AUDIO, 32), None, r"t must be \(2,\)"),
        ((2, 25, 32), (2,), (2, AUDIO, 31), None, r"audio must be \(2, 12, 32\)"),
        ((2, 25, 32), (2,), (2, AUDIO + 1, 32), None, r"audio must be"),
        ((2, 25, 32), (2,), None, (2, 8), r"context_dim is 0"),
    ],
)
def test_shapes_are_checked_at_the_boundary(unet, x, t, audio, context, message) -> None:
    args = [torch.zeros(x), torch.zeros(t, dtype=torch.long)]
    args += [None if audio is None else torch.zeros(audio)]
    args += [None if context is None else torch.zeros(context)]
    with pytest.raises(ValueError, match=message):
        unet(*args)


def test_skip_stack_refuses_to_empty_early() -> None:
    stack = SkipStack()
    stack.push(torch.zeros(1))
    stack.pop("decoder block 0")
    with pytest.raises(RuntimeError, match="skip stack emptied early at decoder block 1"):
        stack.pop("decoder block 1")


def test_outputs_do_not_depend_on_the_batch(unet) -> None:
    g = torch.Generator().manual_seed(3)
    x = torch.randn(5, 25, 48, generator=g)
    audio = torch.randn(5, AUDIO, 48, generator=g)
    t = torch.randint(0, 1000, (5,), generator=g)
    with torch.no_grad():
        together = unet(x, t, audio)
        for k in (0, 2, 4):
            alone = unet(x[k : k + 1], t[k : k + 1], audio[k : k + 1])[0]
            assert torch.equal(alone, together[k])


def test_sinusoidal_embedding_distinguishes_steps() -> None:
    emb = sinusoidal_embedding(torch.tensor([0, 1, 999]), 32)
    assert emb.shape == (3, 32)
    assert emb[0, :16].eq(1).all() and emb[0, 16:].eq(0).all()  # cos(0), sin(0)
    assert (emb[1] - emb[2]).abs().max() > 0.1


def _fused_state(attention: TemporalAttention, key_bias: torch.Tensor) -> dict[str, torch.Tensor]:
    """The attention's parameters in the fused ``qkv`` layout of earlier checkpoints."""
    state = {k: v.clone() for k, v in attention.state_dict().items()}
    q, v = state.pop("qv.weight").chunk(2)
    b_q, b_v = state.pop("qv.bias").chunk(2)
    state["qkv.weight"] = torch.cat([q, state.pop("k.weight"), v])
    state["qkv.bias"] = torch.cat([b_q, key_bias, b_v])
    return state


def test_attention_without_a_key_bias_equals_attention_with_any_key_bias() -> None:
    """Softmax over keys ignores adding q . b_k to all of a query's scores, so a key bias has no
    effect (and no gradient); an earlier fused checkpoint with one loads to the same function."""
    torch.manual_seed(0)
    attention = TemporalAttention(64, 4, 8, level=0).eval()
    for p in attention.parameters():  # non-trivial biases
        torch.nn.init.normal_(p, std=0.2)
    key_bias = torch.randn(64)
    x = to_internal(torch.randn(2, 64, 20))
    with torch.no_grad():
        h = attention.norm(x).squeeze(2)  # (B, C, T)
        w = _fused_state(attention, key_bias)
        qkv = F.conv1d(h, w["qkv.weight"], w["qkv.bias"]).reshape(2, 3, 4, 16, 20)
        q, k, v = qkv.permute(1, 0, 2, 4, 3).unbind(0)  # with the key bias
        mixed = F.scaled_dot_product_attention(q, k, v).transpose(-1, -2).reshape(2, 64, 20)
        reference = x.squeeze(2) + F.conv1d(mixed, attention.proj.weight, attention.proj.bias)
        torch.testing.assert_close(attention(x).squeeze(2), reference, rtol=1e-5, atol=1e-5)

        loaded = TemporalAttention(64, 4, 8, level=0).eval()
        loaded.load_state_dict(_fused_state(attention, key_bias), strict=True)
        for name, p in attention.state_dict().items():
            assert torch.equal(loaded.state_dict()[name], p), name
        assert not hasattr(loaded.k, "bias") or loaded.k.bias is None


def test_unet_module_imports_only_torch_and_its_layers_at_run_time() -> None:
    names = module_level_imports(unet_module)
    ours = {name for name in names if name.startswith("cc_motiongen")}
    assert ours == {"cc_motiongen.model.layers"}, ours
    assert roots(names - ours) <= {"__future__", "collections", "math", "typing", "torch"}, names
