"""The denoiser of a config: the U-Net, or the AudioConditioner wired in front of it.

:func:`build_denoiser` is the one place a config becomes a network. With
``unet.conditioner == "conv"`` it is a :class:`ConditionedDenoiser` (the learned audio encoder of
``conditioning.py`` in front of the ``unet.py`` U-Net); with ``"none"`` an
:class:`AudioFreeDenoiser` (the no-audio ablation: a U-Net without audio input, which ignores the
audio it is given); otherwise the bare :class:`~cc_motiongen.model.unet.TemporalUNet`. All have the
forward
``(x_t (B, 25, T), t (B,), audio (B, A, T) | None, context (B, E) | None) -> (B, 25, T)``.

With ``unet.history_context`` the network is a :class:`ContextDenoiser`: the one of the above
and the :class:`~cc_motiongen.model.conditioning.ContextTransformer` it owns (so EMA,
checkpoints, DDP and ``load_model`` include it). Its ``context`` is then a
:class:`~cc_motiongen.model.conditioning.ContextInputs` (training: the transformer runs inside
the forward), an embedding ``(B, E)`` computed once per phrase by
:meth:`ContextDenoiser.context_embedding` (sampling: no transformer pass per step), or None
(the none token, what context dropout trains).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from cc_motiongen.config import UNetConfig
from cc_motiongen.model.conditioning import AudioConditioner, ContextInputs, ContextTransformer
from cc_motiongen.model.unet import TemporalUNet


class ConditionedDenoiser(nn.Module):
    """AudioConditioner in front of the TemporalUNet; the same forward signature as the U-Net.

    ``audio=None`` feeds zero raw audio through the conditioner, which is what conditioning
    dropout with zeros trains, so None equals explicit zeros here too.
    """

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        self.config = config
        self.conditioner = AudioConditioner(config)
        self.unet = TemporalUNet(config)

    def forward(
        self, x: Tensor, t: Tensor, audio: Tensor | None = None, context: Tensor | None = None
    ) -> Tensor:
        if audio is None:
            audio = x.new_zeros((x.shape[0], self.conditioner.in_channels, x.shape[-1]))
        return self.unet(x, t, self.conditioner(audio), context)


class AudioFreeDenoiser(nn.Module):
    """The U-Net without audio input (``unet.conditioner == "none"``), for the no-audio ablation.

    The config keeps the data's ``audio_channels`` (the sampler featurises and checks audio with
    it); the U-Net inside is built with none, and the audio argument is accepted and ignored.
    """

    def __init__(self, config: UNetConfig) -> None:
        super().__init__()
        self.config = config
        self.unet = TemporalUNet(
            UNetConfig.model_validate({**config.model_dump(), "audio_channels": 0})
        )

    def forward(
        self, x: Tensor, t: Tensor, audio: Tensor | None = None, context: Tensor | None = None
    ) -> Tensor:
        return self.unet(x, t, None, context)


class ContextDenoiser(nn.Module):
    """A denoiser and the ContextTransformer over phrase histories it owns (``history_context``).

    ``context``: :class:`ContextInputs` (embedded here, with gradients), an embedding
    ``(B or 1, E)`` (passed on as it is), or None (the none token's embedding).
    """

    def __init__(self, config: UNetConfig, base: nn.Module) -> None:
        super().__init__()
        self.config = config
        self.base = base
        self.context = ContextTransformer(config)

    def context_embedding(self, inputs: ContextInputs) -> Tensor:
        """``(B, E)``: one transformer pass for a batch of phrase histories."""
        return self.context.embed(inputs)

    def none_inputs(self, batch: int, device: torch.device) -> ContextInputs:
        width = 2 * self.config.motion_channels
        return ContextInputs.none(batch, self.config.context_history, width, device)

    def forward(
        self,
        x: Tensor,
        t: Tensor,
        audio: Tensor | None = None,
        context: Tensor | ContextInputs | None = None,
    ) -> Tensor:
        if context is None:
            context = self.none_inputs(1, x.device)
        if isinstance(context, ContextInputs):
            context = self.context_embedding(context)
        if context.shape[0] == 1 and x.shape[0] != 1:
            context = context.expand(x.shape[0], -1)
        return self.base(x, t, audio, context)


def build_denoiser(config: UNetConfig) -> nn.Module:
    """The denoiser of a config: the U-Net, behind the AudioConditioner when
    ``conditioner == "conv"``, without audio input when ``"none"`` (all with the forward
    ``(x, t, audio, context)``); with ``history_context`` inside a :class:`ContextDenoiser`."""
    if config.conditioner == "conv":
        base: nn.Module = ConditionedDenoiser(config)
    elif config.conditioner == "none":
        base = AudioFreeDenoiser(config)
    else:
        base = TemporalUNet(config)
    return ContextDenoiser(config, base) if config.history_context else base
