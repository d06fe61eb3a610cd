"""The batch-invariant layers: FLOP counts of the direct kernels, the non-oneDNN path, the cast
cache, and that the file imports only torch."""

from __future__ import annotations

import torch
from model_fixtures import AUDIO, module_level_imports, roots, small_unet_config
from torch.utils.flop_counter import FlopCounterMode

import cc_motiongen.model.layers as layers_module
from cc_motiongen.model.layers import Conv, Linear, onednn_dtype, to_external, to_internal
from cc_motiongen.model.unet import TemporalAttention, TemporalUNet


def test_flop_counter_counts_the_direct_convolution() -> None:
    conv = Conv(8, 16, 3)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        conv(torch.randn(2, 8, 10))
    assert counter.get_total_flops() == 2 * (2 * 16 * 8 * 3 * 10)


def test_flop_counter_counts_the_fused_cpu_attention() -> None:
    attention = TemporalAttention(64, 4, 8, level=0)
    frames = 32
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        attention(to_internal(torch.randn(1, 64, frames)))
    projections = 2 * frames * (64 * 192 + 64 * 64)  # qkv and output, 2 FLOPs per MAC
    scores_and_mix = 2 * 2 * frames * frames * 64  # QK^T and AV over all heads
    assert counter.get_total_flops() == projections + scores_and_mix


def test_the_non_onednn_path_computes_the_same_function() -> None:
    """Off CPU float32/bfloat16 (CUDA, MPS, float64) every convolution runs ``F.conv2d`` on the
    channels-last ``(B, C, 1, T)`` layout instead of the direct oneDNN call; here that path runs
    in float64 and must give the oneDNN float32 result, strides, padding and attention included."""
    assert onednn_dtype(torch.zeros(1, dtype=torch.float64)) is None
    torch.manual_seed(0)
    config = small_unet_config(channel_mults=(1, 2, 2), attention_levels=(2,), context_dim=8)
    model = TemporalUNet(config).eval()
    double = TemporalUNet(config).double().eval()
    double.load_state_dict(model.state_dict())
    x, t = torch.randn(3, 25, 37), torch.tensor([5, 400, 999])  # odd length: interpolation
    audio, ctx = torch.randn(3, AUDIO, 37), torch.randn(3, 8)
    with torch.no_grad():
        ours = model(x, t, audio, ctx)
        reference = double(x.double(), t, audio.double(), ctx.double())
    assert ours.shape == reference.shape == (3, 25, 37)
    torch.testing.assert_close(ours.double(), reference, rtol=1e-4, atol=1e-4)


def test_internal_layout_is_channels_last_and_round_trips() -> None:
    x = torch.randn(2, 8, 10)
    h = to_internal(x)
    assert h.shape == (2, 8, 1, 10) and h.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(to_external(h), x) and to_external(h).is_contiguous()


def test_conv_and_linear_match_the_torch_layers_they_replace() -> None:
    torch.manual_seed(0)
    conv, linear = Conv(8, 16, 3, stride=2), Linear(8, 4)
    x, v = torch.randn(3, 8, 11), torch.randn(3, 8)
    with torch.no_grad():
        reference = torch.nn.functional.conv1d(x, conv.weight, conv.bias, 2, 1)
        torch.testing.assert_close(conv(x), reference, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(linear(v), v @ linear.weight.T + linear.bias)


def test_the_cast_cache_follows_in_place_weight_updates() -> None:
    conv, x = Conv(4, 4, 1), torch.randn(1, 4, 6)
    with torch.no_grad():
        before = conv(x)
        conv.weight.mul_(2.0)  # the optimizer's in-place step bumps the version counter
        after = conv(x)
    torch.testing.assert_close(after - conv.bias[:, None], 2 * (before - conv.bias[:, None]))


def test_layers_module_imports_only_torch_at_run_time() -> None:
    assert roots(module_level_imports(layers_module)) <= {"__future__", "torch"}
