"""TemporalUNet: the 1-D denoiser over motion latents (docs/model.md).

The network maps ``(x_t (B, 25, T), t (B,), audio (B, A, T) | None, context (B, E) | None)`` to a
``(B, 25, T)`` prediction and knows nothing of diffusion: at run time this file imports only
torch and its layers (:mod:`cc_motiongen.model.layers`). Its parts:

* sinusoidal step embedding + MLP, FiLM scale/shift in every residual block from the step
  embedding and, when the model has a context width, from the context embedding
  (FiLM: Perez et al. 2018);
* audio concatenated to the motion at the input; the input width is computed as motion + audio
  channels; ``audio=None`` is the unconditional path: zeros of the right shape through the
  same graph, so it equals passing explicit zeros;
* multi-head self-attention over time at configured levels, heads checked against the width;
* strided downsampling, nearest-neighbour upsampling, an explicit skip stack consumed last-in
  first-out, and decoder blocks that interpolate along time when an odd length makes the decoder
  and skip lengths differ, so any length works.

Inside the network activations are ``(B, C, 1, T)`` channels-last, converted once at the input and
the output; every convolution and linear map is a batch-invariant layer of ``layers.py``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cc_motiongen.model.layers import Conv, Linear, to_external, to_internal

if TYPE_CHECKING:  # the config type is only an annotation: no runtime import of the package
    from cc_motiongen.config import UNetConfig

MAX_PERIOD = 10000.0  # longest wavelength of the sinusoidal step embedding (Transformer default)
DOWN_FACTOR = 2  # temporal stride of every downsampling layer


def sinusoidal_embedding(t: Tensor, dim: int, max_period: float = MAX_PERIOD) -> Tensor:
    """``(B,)`` steps -> ``(B, dim)`` sin/cos features at geometrically spaced frequencies."""
    half = dim // 2
    freqs = torch.exp(
        -math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half
    )
    angles = t.float()[:, None] * freqs[None, :]
    emb = torch.cat([torch.cos(angles), torch.sin(angles)], dim=1)
    return F.pad(emb, (0, dim - 2 * half))


class ResBlock(nn.Module):
    """GroupNorm-SiLU-conv, GroupNorm + FiLM(step, context)-SiLU-dropout-conv, plus a skip."""

    def __init__(self, in_ch: int, out_ch: int, config: UNetConfig) -> None:
        super().__init__()
        k, groups = config.kernel_size, config.norm_groups
        self.norm1 = nn.GroupNorm(groups, in_ch)
        self.conv1 = Conv(in_ch, out_ch, k)
        self.film = Linear(config.time_embed_dim, 2 * out_ch)
        self.context_film = Linear(config.context_dim, 2 * out_ch) if config.context_dim else None
        self.norm2 = nn.GroupNorm(groups, out_ch)
        self.dropout = nn.Dropout(config.dropout)
        self.conv2 = Conv(out_ch, out_ch, k)
        self.skip = Conv(in_ch, out_ch) if in_ch != out_ch else nn.Identity()

    def forward(self, x: Tensor, emb: Tensor, context: Tensor | None) -> Tensor:
        h = self.conv1(F.silu(self.norm1(x)))  # (B, out, 1, T)
        film = self.film(emb)  # (B, 2 * out); emb is already SiLU-activated
        if self.context_film is not None and context is not None:
            film = film + self.context_film(context)
        scale, shift = film[:, :, None, None].chunk(2, dim=1)
        h = torch.addcmul(shift, self.norm2(h), 1 + scale)  # FiLM: norm(h) * (1 + scale) + shift
        h = self.conv2(self.dropout(F.silu(h)))
        return self.skip(x) + h


class TemporalAttention(nn.Module):
    """Pre-norm multi-head self-attention over time with a residual, via fused SDPA.

    Queries and values have a bias, keys none: softmax over the keys is invariant to adding
    ``q . b_k`` to all of a query's scores, so a key bias could never receive a gradient.
    Checkpoints with the fused ``qkv`` projection of earlier versions load unchanged in effect.
    """

    def __init__(self, channels: int, heads: int, groups: int, level: int) -> None:
        super().__init__()
        if heads <= 0 or channels % heads:
            raise ValueError(
                f"attention at level {level}: unet.attention_heads={heads} does not divide the "
                f"width {channels}; choose a head count that divides {channels}"
            )
        self.heads = heads
        self.norm = nn.GroupNorm(groups, channels)
        self.qv = Conv(channels, 2 * channels)
        self.k = Conv(channels, channels, bias=False)
        self.proj = Conv(channels, channels)

    def forward(self, x: Tensor) -> Tensor:
        b, c, _, t = x.shape  # channels-last: memory is (B, 1, T, C)
        h = self.norm(x)
        qv = self.qv(h).permute(0, 2, 3, 1).reshape(b, t, 2, self.heads, -1)
        q, v = qv.permute(2, 0, 3, 1, 4).unbind(0)  # (B, heads, T, d), d contiguous
        k = self.k(h).permute(0, 2, 3, 1).reshape(b, t, self.heads, -1).transpose(1, 2)
        out = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, 1, t, c)
        return x + self.proj(out.permute(0, 3, 1, 2))  # back to (B, C, 1, T) channels-last

    def _load_from_state_dict(
        self, state_dict: dict[str, Tensor], prefix: str, *args: object, **kwargs: object
    ) -> None:
        fused = prefix + "qkv.weight"
        if fused in state_dict:  # (3C, C, k) fused q/k/v and a (3C,) bias: split, drop b_k
            q, k, v = state_dict.pop(fused).chunk(3)
            bias = state_dict.pop(prefix + "qkv.bias", None)
            state_dict[prefix + "qv.weight"], state_dict[prefix + "k.weight"] = torch.cat([q, v]), k
            if bias is not None:
                b_q, _, b_v = bias.chunk(3)
                state_dict[prefix + "qv.bias"] = torch.cat([b_q, b_v])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


class Upsample(nn.Module):
    """Nearest-neighbour x2 along time, then a convolution to the shallower level's width."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int) -> None:
        super().__init__()
        self.conv = Conv(in_ch, out_ch, kernel)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(F.interpolate(x, scale_factor=(1, DOWN_FACTOR), mode="nearest"))


class DecoderBlock(nn.Module):
    """Concatenate the skip, project to the width, run a residual block."""

    def __init__(self, in_ch: int, skip_ch: int, out_ch: int, config: UNetConfig) -> None:
        super().__init__()
        self.project = Conv(in_ch + skip_ch, out_ch)
        self.res = ResBlock(out_ch, out_ch, config)

    def forward(self, x: Tensor, skip: Tensor, emb: Tensor, context: Tensor | None) -> Tensor:
        if x.shape[-1] != skip.shape[-1]:  # odd lengths: ceil-halving then doubling overshoots
            # linear along time (bilinear with a height of 1 is exactly that)
            x = F.interpolate(x, size=(1, skip.shape[-1]), mode="bilinear", align_corners=False)
        return self.res(self.project(torch.cat([x, skip], dim=1)), emb, context)


class SkipStack:
    """Encoder activations, consumed last-in first-out by the decoder."""

    def __init__(self) -> None:
        self._items: list[Tensor] = []

    def __len__(self) -> int:
        return len(self._items)

    def push(self, x: Tensor) -> None:
        self._items.append(x)

    def pop(self, where: str) -> Tensor:
        if not self._items:
            raise RuntimeError(
                f"skip stack emptied early at {where}: the decoder consumes more skips than the "
                "encoder pushed, so encoder and decoder structures disagree"
            )
        return self._items.pop()


class Level(nn.Module):
    """The blocks of one resolution: residual blocks, optional attention after each."""

    def __init__(self, blocks: Sequence[nn.Module], attention: Sequence[nn.Module]) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(blocks)
        self.attention = nn.ModuleList(attention)  # empty, or one per block


def _attention(config: UNetConfig, level: int) -> list[nn.Module]:
    if level not in config.attention_levels:
        return []
    width = config.level_width(level)
    return [
        TemporalAttention(width, config.attention_heads, config.norm_groups, level)
        for _ in range(config.num_res_blocks)
    ]


def unet_audio_channels(config: UNetConfig) -> int:
    """Width of the audio the U-Net itself receives (after the conditioner, when there is one)."""
    return config.conditioner_channels if config.conditioner == "conv" else config.audio_channels


class TemporalUNet(nn.Module):
    """1-D U-Net denoiser ``(x_t, t, audio, context) -> (B, motion_channels, T)``."""

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        self.config = config
        self.motion_channels = config.motion_channels
        self.audio_channels = unet_audio_channels(config)
        self.in_channels = self.motion_channels + self.audio_channels  # computed, never configured
        widths = [config.level_width(i) for i in range(len(config.channel_mults))]
        self.time_mlp = nn.Sequential(
            Linear(config.base_channels, config.time_embed_dim),
            nn.SiLU(),
            Linear(config.time_embed_dim, config.time_embed_dim),
        )
        self.input_proj = Conv(self.in_channels, config.base_channels, config.kernel_size)
        self.encoder, self.downsample = self._build_encoder(widths)
        self.decoder, self.upsample = self._build_decoder(widths)
        self.out_norm = nn.GroupNorm(config.norm_groups, widths[0])  # the decoder ends at level 0
        self.out_conv = Conv(widths[0], self.motion_channels, config.kernel_size)

    def _build_encoder(self, widths: list[int]) -> tuple[nn.ModuleList, nn.ModuleList]:
        cfg, levels, downs = self.config, nn.ModuleList(), nn.ModuleList()
        in_ch = cfg.base_channels
        for level, width in enumerate(widths):
            blocks = [
                ResBlock(in_ch if i == 0 else width, width, cfg) for i in range(cfg.num_res_blocks)
            ]
            levels.append(Level(blocks, _attention(cfg, level)))
            if level < len(widths) - 1:
                downs.append(Conv(width, width, cfg.kernel_size, stride=DOWN_FACTOR))
            in_ch = width
        return levels, downs

    def _build_decoder(self, widths: list[int]) -> tuple[nn.ModuleList, nn.ModuleList]:
        cfg, levels, ups = self.config, nn.ModuleList(), nn.ModuleList()
        for level in reversed(range(len(widths))):
            width = widths[level]
            blocks = [DecoderBlock(width, width, width, cfg) for _ in range(cfg.num_res_blocks)]
            levels.append(Level(blocks, _attention(cfg, level)))
            if level > 0:
                ups.append(Upsample(width, widths[level - 1], cfg.kernel_size))
        return levels, ups

    def forward(
        self, x: Tensor, t: Tensor, audio: Tensor | None = None, context: Tensor | None = None
    ) -> Tensor:
        """``x (B, motion, T)``, ``t (B,)``, ``audio (B, A, T)`` or None, ``context (B, E)``."""
        audio, context = self._check_inputs(x, t, audio, context)
        steps = sinusoidal_embedding(t, self.config.base_channels).to(x.dtype)
        emb = F.silu(self.time_mlp(steps))
        h = self.input_proj(to_internal(torch.cat([x, audio], dim=1) if self.audio_channels else x))
        skips = SkipStack()
        for i, level in enumerate(self.encoder):
            h = self._run_level(cast(Level, level), h, emb, context, skips=None, push=skips)
            if i < len(self.downsample):
                h = self.downsample[i](h)
        for i, level in enumerate(self.decoder):
            h = self._run_level(cast(Level, level), h, emb, context, skips=skips, push=None)
            if i < len(self.upsample):
                h = self.upsample[i](h)
        if len(skips):
            raise RuntimeError(f"{len(skips)} encoder skips were left unconsumed by the decoder")
        return to_external(self.out_conv(F.silu(self.out_norm(h))))  # (B, motion, T)

    @staticmethod
    def _run_level(
        level: Level,
        h: Tensor,
        emb: Tensor,
        context: Tensor | None,
        skips: SkipStack | None,
        push: SkipStack | None,
    ) -> Tensor:
        for j, block in enumerate(level.blocks):
            if skips is not None:
                h = block(h, skips.pop(f"decoder block {j}"), emb, context)
            else:
                h = block(h, emb, context)
            if len(level.attention):
                h = level.attention[j](h)
            if push is not None:
                push.push(h)
        return h

    def _check_inputs(
        self, x: Tensor, t: Tensor, audio: Tensor | None, context: Tensor | None
    ) -> tuple[Tensor, Tensor | None]:
        if x.ndim != 3 or x.shape[1] != self.motion_channels:
            raise ValueError(
                f"TemporalUNet: x must be (B, {self.motion_channels}, T), found {tuple(x.shape)}"
            )
        b, _, frames = x.shape
        if t.shape != (b,):
            raise ValueError(
                f"TemporalUNet: t must be ({b},) for x {tuple(x.shape)}, found {tuple(t.shape)}"
            )
        return self._check_audio(audio, b, frames, x), self._check_context(context, b, x)

    def _check_audio(self, audio: Tensor | None, b: int, frames: int, x: Tensor) -> Tensor:
        expected = (b, self.audio_channels, frames)
        if audio is None:  # the unconditional path: zeros through the same graph
            return x.new_zeros(expected)
        if self.audio_channels == 0:
            raise ValueError(
                "TemporalUNet: this model has no audio input (audio_channels=0) but audio was given"
            )
        if tuple(audio.shape) != expected:
            raise ValueError(
                f"TemporalUNet: audio must be {expected} (batch, audio channels, the motion's "
                f"frame count), found {tuple(audio.shape)}; resample it with AudioMotionAligner"
            )
        return audio.to(x.dtype)

    def _check_context(self, context: Tensor | None, b: int, x: Tensor) -> Tensor | None:
        width = self.config.context_dim
        if context is None:
            return x.new_zeros((b, width)) if width else None
        if not width:
            raise ValueError(
                "TemporalUNet: context was given but unet.context_dim is 0; set "
                "unet.context_dim to the context embedding width"
            )
        if tuple(context.shape) != (b, width):
            raise ValueError(
                f"TemporalUNet: context must be ({b}, {width}), found {tuple(context.shape)}"
            )
        return context.to(x.dtype)
