"""The denoiser as the diffusion process sees it, and classifier-free guidance over it
(Ho & Salimans 2022).

:class:`Denoiser` is the call signature every denoiser has (the U-Net, the conditioned U-Net, a
test's analytic model): ``(x_t (B, C, T), t (B,), audio (B, D, T) | None, context (B, E) | None)
-> (B, C, T)``. :class:`Guidance` evaluates one with classifier-free guidance: one batched forward
over ``[cond, uncond]``, split with ``chunk(2)``, ``uncond + w (cond - uncond)``; ``w = 1`` is
purely conditional (one plain forward). The unconditional half has zero audio and the same
context, which is what conditioning dropout with zeros trains.

``w`` is one number or one per channel (``(C,)``). :func:`sampling_scales` caps the guidance of
the latent's style channels (``MotionDim.STYLE``: tension, momentum, stability): the
unconditional model stands still and tense (tension 1.47x the data's median, root speed
0.39x), so guidance that pulls the path off it also pushes tension below the data's
(docs/model.md has the measurement).
"""

from __future__ import annotations

import contextlib
from typing import Protocol

import torch
from torch import Tensor

from cc_motiongen.config import SamplingConfig
from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim

Scale = float | Tensor  # one guidance scale, or one per channel (C,)


class Denoiser(Protocol):
    """``(x_t (B, C, T), t (B,) long, audio (B, D, T) | None, context (B, E) | None) -> (B, C, T)``;
    ``audio=None`` is the unconditional path."""

    def __call__(
        self, x_t: Tensor, t: Tensor, audio: Tensor | None, context: Tensor | None, /
    ) -> Tensor: ...


class Guidance:
    """Classifier-free guidance for ``n`` candidates, one batched forward over ``[cond, uncond]``.

    ``audio`` and ``context`` have a batch of 1 or ``n``; ``scale`` is one number or one per
    channel ``(C,)``. With every scale 1 or no audio, one plain forward. ``autocast`` (e.g. the
    sampler's precision context) is entered around each forward only; the guidance arithmetic
    stays float32.
    """

    def __init__(
        self,
        model: Denoiser,
        audio: Tensor | None,
        context: Tensor | None,
        scale: Scale,
        n: int,
        autocast: contextlib.AbstractContextManager | None = None,
    ) -> None:
        self.model, self.n = model, n
        self.scale: Scale
        if isinstance(scale, Tensor):  # (1, C, 1): broadcast over candidates and time
            device = scale.device if audio is None else audio.device
            self.scale = scale.float().view(1, -1, 1).to(device)
        else:
            self.scale = float(scale)
        self.autocast = contextlib.nullcontext() if autocast is None else autocast
        self.guided = audio is not None and not _all_one(self.scale)
        audio = None if audio is None else expand_batch(audio, n, "audio")
        context = None if context is None else expand_batch(context, n, "context")
        if audio is not None and self.guided:
            audio = torch.cat([audio, torch.zeros_like(audio)])
            context = None if context is None else torch.cat([context, context])
        self.audio, self.context = audio, context

    def __call__(self, x: Tensor, t: int) -> Tensor:
        """The guided prediction ``(n, C, T)`` float32 at step ``t`` for ``x (n, C, T)``."""
        x_in = torch.cat([x, x]) if self.guided else x
        t_in = torch.full((x_in.shape[0],), t, dtype=torch.long, device=x.device)
        with self.autocast:
            out = self.model(x_in, t_in, self.audio, self.context)
        out = out.float()
        if not self.guided:
            return out
        cond, uncond = out.chunk(2)
        if isinstance(self.scale, Tensor) and self.scale.shape[1] != out.shape[1]:
            raise ShapeError(
                "one guidance scale per channel", expected=out.shape[1], found=self.scale.shape[1]
            )
        return torch.lerp(uncond, cond, self.scale)  # uncond + w (cond - uncond), one pass


def sampling_scales(sampling: SamplingConfig) -> Scale:
    """``sampling.guidance_scale`` for every channel but the style channels
    (``MotionDim.STYLE``), which are guided at most at ``sampling.style_guidance_scale``:
    ``(C,)``, or the one number when the two agree. A cap, not a second scale, so that
    guidance 0 stays the unconditional model and 1 the conditional one on every channel."""
    style = min(sampling.style_guidance_scale, sampling.guidance_scale)
    if style == sampling.guidance_scale:
        return sampling.guidance_scale
    scale = torch.full((MotionDim.CHANNELS,), sampling.guidance_scale)
    scale[list(MotionDim.STYLE)] = style
    return scale


def _all_one(scale: Scale) -> bool:
    return bool((scale == 1.0).all()) if isinstance(scale, Tensor) else scale == 1.0


def expand_batch(x: Tensor, n: int, name: str) -> Tensor:
    """``x (1 or n, ...)`` -> a view ``(n, ...)``: a condition shared by, or one per, candidate."""
    if x.shape[0] not in (1, n):
        raise ShapeError(
            f"{name} batch must be 1 or the candidate count",
            expected=f"1 or {n}",
            found=tuple(x.shape),
        )
    return x.expand(n, *x.shape[1:])
