"""Conditioning modules: audio alignment, the learned audio encoder, global context
(docs/model.md, docs/context.md).

* :class:`AudioMotionAligner`: audio features time-major ``(T, D)`` or channel-first
  ``(D, T)`` (batched or not) in, decided from the known feature width ``D``; channel-first
  ``(B, D, frames)`` out, linearly resampled to the motion's frame count (ends aligned, like
  :func:`cc_motiongen.types.resample_time`).
* :class:`AudioConditioner`: a convolutional encoder over time that keeps the length and
  checks its input width; selected with ``unet.conditioner = "conv"`` instead of raw concatenation,
  and wired in front of the U-Net by ``model/denoiser.py``.
* :class:`ContextTransformer`: phrase-embedding history, pooled audio, optional style and
  section ids and an optional bar phase -> one ``(B, context_dim)`` embedding, which the U-Net uses
  for FiLM in every residual block (``context`` argument of its forward).
  :meth:`ContextTransformer.embed` takes a batch of phrase histories (:class:`ContextInputs`,
  built from ``data/history.py``), absent inputs masked per sample, no history the learned
  "none" token (docs/context.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cc_motiongen.config import UNetConfig
from cc_motiongen.errors import ConfigError, ShapeError
from cc_motiongen.model.layers import Conv

TOKEN_KINDS = ("query", "audio", "history", "style", "section", "bar_phase", "position")
FEEDFORWARD_MULT = 4


class AudioMotionAligner(nn.Module):
    """Audio features in either layout -> channel-first ``(B, D, frames)`` at the motion length."""

    def __init__(self, feature_dim: int) -> None:
        super().__init__()
        if feature_dim <= 0:
            raise ConfigError(
                "feature_dim must be positive", key="audio.feature_dim", found=feature_dim
            )
        self.feature_dim = feature_dim

    def forward(self, audio: Tensor | np.ndarray, frames: int) -> Tensor:
        """``(T, D)``, ``(D, T)``, ``(B, T, D)`` or ``(B, D, T)`` -> ``(B, D, frames)`` float32.

        When ``T == D`` the layout is ambiguous and channel-first (the model's layout) is assumed.
        """
        x = torch.as_tensor(audio).float()
        if x.ndim == 2:
            x = x.unsqueeze(0)
        if x.ndim != 3:
            raise ShapeError(
                "audio must be (T, D), (D, T), (B, T, D) or (B, D, T)",
                expected=f"D = {self.feature_dim}",
                found=tuple(x.shape),
            )
        if x.shape[1] != self.feature_dim:
            if x.shape[2] != self.feature_dim:
                raise ShapeError(
                    "no axis of the audio has the feature width; featurize with the same audio "
                    "config as the model",
                    expected=f"an axis of {self.feature_dim}",
                    found=tuple(x.shape),
                )
            x = x.transpose(1, 2)  # time-major -> channel-first
        return resample_frames(x.contiguous(), frames)


def resample_frames(x: Tensor, frames: int) -> Tensor:
    """Linear resampling of ``(B, C, T)`` to ``frames`` along time, first and last frames kept."""
    if frames <= 0:
        raise ShapeError("frames must be positive", expected="> 0", found=frames)
    if x.shape[-1] == frames:
        return x
    if x.shape[-1] == 1:
        return x.expand(*x.shape[:-1], frames).contiguous()
    return F.interpolate(x, size=frames, mode="linear", align_corners=True)


class AudioConditioner(nn.Module):
    """Convolutional audio encoder ``(B, audio_channels, T) -> (B, conditioner_channels, T)``."""

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        width, groups = config.conditioner_channels, config.norm_groups
        if width % groups:
            raise ConfigError(
                f"unet.norm_groups={groups} does not divide unet.conditioner_channels={width}",
                key="unet.conditioner_channels",
            )
        self.in_channels = config.audio_channels
        layers: list[nn.Module] = []
        in_ch = config.audio_channels
        for i in range(config.conditioner_layers):
            layers.append(Conv(in_ch, width, config.kernel_size))
            if i < config.conditioner_layers - 1:
                layers += [nn.GroupNorm(groups, width), nn.SiLU()]
            in_ch = width
        self.net = nn.Sequential(*layers)

    def forward(self, audio: Tensor) -> Tensor:
        if audio.ndim != 3 or audio.shape[1] != self.in_channels:
            raise ShapeError(
                "AudioConditioner input must be (B, audio_channels, T); set unet.audio_channels "
                "to the feature width of the data",
                expected=f"(B, {self.in_channels}, T)",
                found=tuple(audio.shape),
            )
        return self.net(audio)


@dataclass(frozen=True)
class ContextInputs:
    """A batch of phrase histories (``data/history.py``), what :meth:`ContextTransformer.embed`
    and a context denoiser's forward take.

    ``history (B, H, 2C)`` summaries, most recent first, rows past ``count (B,)`` long ignored
    (``count == 0``: the none token); ``position (B, 2)``; ``bar_phase (B,)`` with ``has_bars
    (B,)`` bool; ``style_ids``/``section_ids (B,)`` long, -1 absent.
    """

    history: Tensor
    count: Tensor
    position: Tensor
    bar_phase: Tensor
    has_bars: Tensor
    style_ids: Tensor
    section_ids: Tensor

    @classmethod
    def none(cls, batch: int, history: int, width: int, device: torch.device) -> ContextInputs:
        """No context at all: the none token and nothing else (context dropout's input)."""
        long = torch.full((batch,), -1, dtype=torch.long, device=device)
        return cls(
            history=torch.zeros(batch, history, width, device=device),
            count=torch.zeros(batch, dtype=torch.long, device=device),
            position=torch.zeros(batch, 2, device=device),
            bar_phase=torch.zeros(batch, device=device),
            has_bars=torch.zeros(batch, dtype=torch.bool, device=device),
            style_ids=long,
            section_ids=long.clone(),
        )

    def to(self, device: torch.device) -> ContextInputs:
        return ContextInputs(*(getattr(self, k).to(device) for k in self.__dataclass_fields__))

    def dropped(self, drop: Tensor) -> ContextInputs:
        """Samples where ``drop (B,)`` bool is set replaced by :meth:`none` (context dropout)."""
        keep = ~drop.to(self.count.device)
        return ContextInputs(
            history=self.history * keep[:, None, None],
            count=self.count * keep,
            position=self.position * keep[:, None],
            bar_phase=self.bar_phase * keep,
            has_bars=self.has_bars & keep,
            style_ids=torch.where(keep, self.style_ids, -1),
            section_ids=torch.where(keep, self.section_ids, -1),
        )


class ContextTransformer(nn.Module):
    """History, pooled audio, style/section ids and bar phase -> ``(B, context_dim)``.

    Every present input becomes one token (history: one per phrase, with a learned position),
    tagged with a learned kind embedding; a pre-norm Transformer encoder runs over them and a
    learned query token's output is the embedding. Absent inputs add no token.
    """

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        dim = config.context_dim
        if dim <= 0:
            raise ConfigError(
                "ContextTransformer needs unet.context_dim > 0", key="unet.context_dim", found=dim
            )
        self.config = config
        self.query = nn.Parameter(torch.randn(1, 1, dim) / math.sqrt(dim))
        self.kind = nn.Embedding(len(TOKEN_KINDS), dim)
        self.audio_proj = nn.Linear(2 * config.audio_channels, dim)
        self.motion_proj = nn.Linear(2 * config.motion_channels, dim)
        self.history_pos = nn.Embedding(config.context_history, dim)
        self.style = nn.Embedding(config.num_styles, dim) if config.num_styles else None
        self.section = nn.Embedding(config.num_sections, dim) if config.num_sections else None
        self.bar_phase = nn.Linear(2, dim)
        layer = nn.TransformerEncoderLayer(
            dim,
            config.context_heads,
            FEEDFORWARD_MULT * dim,
            dropout=config.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(
            layer, config.context_layers, enable_nested_tensor=False
        )
        self.out = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, dim))
        self.none_history = nn.Parameter(torch.randn(dim) / math.sqrt(dim))  # no phrase before
        self.position = nn.Linear(2, dim)

    def embed(self, inputs: ContextInputs) -> Tensor:
        """A batch of phrase histories -> ``(B, context_dim)``; absent inputs are masked per
        sample, ``count == 0`` is the none token (one pass for the whole batch)."""
        h = inputs.history
        limit = self.config.context_history
        if h.ndim != 3 or h.shape[-1] != 2 * self.config.motion_channels or h.shape[1] > limit:
            raise ShapeError(
                "history summaries must be (B, H <= context_history, 2 * motion_channels)",
                expected=f"(B, <= {limit}, {2 * self.config.motion_channels})",
                found=tuple(h.shape),
            )
        batch, slots = h.shape[0], h.shape[1]
        count = inputs.count.to(h.device).long()
        history = self._history(self.motion_proj(h.float()))  # (B, H, E)
        first = (count == 0)[:, None, None] & (torch.arange(slots, device=h.device) == 0)[:, None]
        history = torch.where(first, self.none_history + self.history_pos.weight[0], history)
        tokens = [
            self._tag(history, "history"),
            self._tag(self.position(inputs.position.float())[:, None], "position"),
            self._tag(self._phase_token(inputs.bar_phase), "bar_phase"),
            self._tag(self._label(self.style, inputs.style_ids), "style"),
            self._tag(self._label(self.section, inputs.section_ids), "section"),
        ]
        valid = torch.arange(slots, device=h.device)[None] < count.clamp(min=1)[:, None]
        present = torch.stack(
            [
                torch.ones_like(inputs.has_bars),
                inputs.has_bars,
                _known(self.style, inputs.style_ids),
                _known(self.section, inputs.section_ids),
            ],
            dim=1,
        )
        query = self.query.expand(batch, -1, -1) + self.kind.weight[0]
        seq = torch.cat([query, *tokens], dim=1)  # (B, 1 + H + 4, E)
        keep = torch.cat([torch.ones_like(count, dtype=torch.bool)[:, None], valid, present], 1)
        return self.out(self.encoder(seq, src_key_padding_mask=~keep)[:, 0])

    def _phase_token(self, phase: Tensor) -> Tensor:
        angle = 2 * math.pi * phase.float().reshape(-1, 1)
        return self.bar_phase(torch.cat([torch.sin(angle), torch.cos(angle)], dim=1))[:, None]

    def _label(self, table: nn.Embedding | None, ids: Tensor) -> Tensor:
        """``(B, 1, E)`` label tokens; absent ids (-1, or no table) give a masked zero token."""
        if table is None:
            return self.query.new_zeros(ids.shape[0], 1, self.config.context_dim)
        return table(ids.long().clamp(0, table.num_embeddings - 1))[:, None]

    def phrase_embedding(self, motion: Tensor) -> Tensor:
        """``(B, motion_channels, T)`` of a finished phrase -> ``(B, context_dim)`` history."""
        _check_channels(motion, self.config.motion_channels, "motion")
        return self.motion_proj(_mean_std(motion))

    def forward(
        self,
        history: Tensor | None = None,
        audio: Tensor | None = None,
        style_ids: Tensor | None = None,
        section_ids: Tensor | None = None,
        bar_phase: Tensor | None = None,
    ) -> Tensor:
        """``history (B, H, E)``, ``audio (B, D, T)``, ids ``(B,)`` long, ``bar_phase (B,)``."""
        tokens = self._tokens(history, audio, style_ids, section_ids, bar_phase)
        batch = tokens[0].shape[0]
        query = self.query.expand(batch, -1, -1) + self.kind.weight[0]
        seq = torch.cat([query, *tokens], dim=1)  # (B, 1 + tokens, E)
        return self.out(self.encoder(seq)[:, 0])

    def _tokens(self, history, audio, style_ids, section_ids, bar_phase) -> list[Tensor]:
        tokens: list[Tensor] = []
        if audio is not None:
            _check_channels(audio, self.config.audio_channels, "audio")
            tokens.append(self._tag(self.audio_proj(_mean_std(audio))[:, None], "audio"))
        if history is not None:
            tokens.append(self._tag(self._history(history), "history"))
        if style_ids is not None:
            tokens.append(self._tag(_lookup(self.style, style_ids, "style")[:, None], "style"))
        if section_ids is not None:
            ids = _lookup(self.section, section_ids, "section")
            tokens.append(self._tag(ids[:, None], "section"))
        if bar_phase is not None:
            angle = 2 * math.pi * bar_phase.float().reshape(-1, 1)
            feats = torch.cat([torch.sin(angle), torch.cos(angle)], dim=1)
            tokens.append(self._tag(self.bar_phase(feats)[:, None], "bar_phase"))
        if not tokens:
            raise ShapeError(
                "ContextTransformer needs at least one input",
                expected="history, audio, style_ids, section_ids or bar_phase",
            )
        batches = {tok.shape[0] for tok in tokens}
        if len(batches) != 1:
            raise ShapeError("context inputs have different batch sizes", found=sorted(batches))
        return tokens

    def _history(self, history: Tensor) -> Tensor:
        dim, limit = self.config.context_dim, self.config.context_history
        if history.ndim != 3 or history.shape[-1] != dim or not 1 <= history.shape[1] <= limit:
            raise ShapeError(
                "history must be (B, H, context_dim) with 1 <= H <= context_history",
                expected=f"(B, 1..{limit}, {dim})",
                found=tuple(history.shape),
            )
        positions = torch.arange(history.shape[1], device=history.device)
        return history + self.history_pos(positions)[None]

    def _tag(self, tokens: Tensor, kind: str) -> Tensor:
        return tokens + self.kind.weight[TOKEN_KINDS.index(kind)]


def _known(table: nn.Embedding | None, ids: Tensor) -> Tensor:
    """``(B,)`` bool: the ids that name a row of ``table`` (-1 and a missing table: absent)."""
    size = 0 if table is None else table.num_embeddings
    return (ids >= 0) & (ids < size)


def _mean_std(x: Tensor) -> Tensor:
    """``(B, C, T)`` -> ``(B, 2C)``: mean and standard deviation over time."""
    return torch.cat([x.mean(dim=-1), x.std(dim=-1, unbiased=False)], dim=1)


def _check_channels(x: Tensor, channels: int, name: str) -> None:
    if x.ndim != 3 or x.shape[1] != channels:
        raise ShapeError(
            f"{name} must be (B, {channels}, T)",
            expected=f"(B, {channels}, T)",
            found=tuple(x.shape),
        )


def _lookup(table: nn.Embedding | None, ids: Tensor, name: str) -> Tensor:
    size = 0 if table is None else table.num_embeddings
    if ids.ndim != 1 or ids.numel() == 0 or ids.min() < 0 or ids.max() >= size:
        raise ShapeError(
            f"{name} ids must be (B,) in 0..{size - 1} (unet.num_{name}s)",
            expected=f"0..{size - 1}",
            found=ids.tolist(),
        )
    assert table is not None  # size > 0 here
    return table(ids.long())
