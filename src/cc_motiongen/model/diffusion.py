"""Gaussian diffusion: schedules, losses, DDIM/DDPM sampling, guidance, clipping (paper 9).

Notation (one name per concept, as in DDPM/DDIM and improved-diffusion): ``x_start`` is the clean
motion x0, ``x_t`` the noised sample at step t, ``eps`` the Gaussian noise, ``alphas_cumprod`` the
cumulative product of ``1 - betas``; ``v = sqrt(alphas_cumprod) eps - sqrt(1 - alphas_cumprod) x0``.

* Schedules are computed in float64 and stored as float32 buffers named like the formulas (9.1);
  the sampler reads its per-step scalars from the float64 values.
* ``training_losses`` is the MSE of the model output against the eps, x0 or v target (9.2).
* One update, :meth:`GaussianDiffusion.ddim_step`, serves both samplers (9.3): DDIM with ``eta``,
  and the full DDPM reverse process as that step with ``eta = 1`` over every step, which equals the
  DDPM posterior ``q(x_{t-1} | x_t, x0)``.
* Classifier-free guidance is one batched forward over ``[cond, uncond]`` (9.4); the
  unconditional half gets zero audio and the same context.
* x0 clipping happens in physical units (9.5): :class:`PhysicalClip`.
* Randomness is an argument: one ``torch.Generator`` per candidate draws that candidate's noise.

The denoiser is always an argument, never an attribute (STYLE 2).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple, cast

import numpy as np
import torch
from torch import Tensor, nn

from cc_motiongen.config import DiffusionConfig, SanityConfig
from cc_motiongen.device import autocast
from cc_motiongen.errors import ConfigError, ShapeError
from cc_motiongen.types import MotionDim

Denoiser = Callable[..., Tensor]  # (x_t (B,C,T), t (B,), audio (B,D,T) | None, context) -> (B,C,T)
Clip = Callable[[Tensor], Tensor]
MAX_BETA = 0.999  # cosine schedule cap, so the last steps stay invertible (Nichol & Dhariwal)
SPACINGS = ("leading", "trailing")


def linear_betas(timesteps: int, beta_start: float, beta_end: float) -> Tensor:
    """DDPM's linear betas, float64 ``(T,)``."""
    return torch.linspace(beta_start, beta_end, timesteps, dtype=torch.float64)


def cosine_betas(timesteps: int, s: float, max_beta: float = MAX_BETA) -> Tensor:
    """Improved-DDPM cosine schedule: ``alpha_bar(t) = cos((t/T + s) / (1 + s) * pi/2)^2``."""
    steps = torch.arange(timesteps + 1, dtype=torch.float64) / timesteps
    alpha_bar = torch.cos((steps + s) / (1 + s) * math.pi / 2) ** 2
    return (1 - alpha_bar[1:] / alpha_bar[:-1]).clamp(max=max_beta)


def make_betas(config: DiffusionConfig) -> Tensor:
    if config.schedule == "linear":
        return linear_betas(config.timesteps, config.beta_start, config.beta_end)
    return cosine_betas(config.timesteps, config.cosine_s)


def ddim_timesteps(timesteps: int, steps: int, spacing: str) -> list[int]:
    """Descending sampling steps. ``leading``: ``k * (T // steps)``, diffusers' default;
    ``trailing``: ``round(T - k * T / steps) - 1``, which starts at the last training step."""
    if not 1 <= steps <= timesteps:
        raise ConfigError(
            "sampling steps out of range",
            key="sampling.steps",
            expected=f"1..{timesteps}",
            found=steps,
        )
    if spacing == "leading":
        ts = np.arange(steps) * (timesteps // steps)
    elif spacing == "trailing":
        ts = np.round(np.arange(timesteps, 0, -timesteps / steps)).astype(np.int64) - 1
    else:
        raise ConfigError(
            "unknown timestep spacing",
            key="diffusion.timestep_spacing",
            expected=SPACINGS,
            found=spacing,
        )
    return sorted({int(t) for t in ts}, reverse=True)


class SampleInputs(NamedTuple):
    """What a sampler call is conditioned on, as passed to ``ddim_sample``/``ddpm_sample``."""

    audio: Tensor | None
    generators: list[torch.Generator]
    guidance_scale: float
    clip: Clip | None
    context: Tensor | None
    inpaint: tuple[Tensor, Tensor] | None
    precision: torch.dtype | None


class LossTerms(NamedTuple):
    """Training loss of one batch: ``loss`` = mean of ``per_sample`` (the pure MSE)."""

    loss: Tensor  # scalar, differentiable
    mse: Tensor  # scalar, detached copy of the MSE for logging
    x0_pred: Tensor  # (B, C, T) x0 implied by the model output, differentiable
    per_sample: Tensor  # (B,) MSE of each sample


class DDIMStep(NamedTuple):
    prev_sample: Tensor  # (B, C, T) x at the previous (less noisy) step
    pred_x0: Tensor  # (B, C, T) x0 estimate, after clipping
    std: float  # standard deviation of the noise added (0 for eta = 0)


class GaussianDiffusion(nn.Module):
    """Schedule buffers plus the loss and samplers; the denoiser is passed to each method."""

    def __init__(self, config: DiffusionConfig) -> None:
        super().__init__()
        self.config = config
        self.num_timesteps = config.timesteps
        self.prediction = config.prediction
        betas = make_betas(config)  # float64 throughout, stored float32
        alphas_cumprod = torch.cumprod(1 - betas, dim=0)
        prev = torch.cat([torch.ones(1, dtype=torch.float64), alphas_cumprod[:-1]])
        posterior_variance = betas * (1 - prev) / (1 - alphas_cumprod)
        self._alphas_cumprod64 = alphas_cumprod.tolist()  # per-step scalars of the sampler
        tables = {
            "betas": betas,
            "alphas_cumprod": alphas_cumprod,
            "alphas_cumprod_prev": prev,
            "sqrt_alphas_cumprod": alphas_cumprod.sqrt(),
            "sqrt_one_minus_alphas_cumprod": (1 - alphas_cumprod).sqrt(),
            "sqrt_recip_alphas_cumprod": (1 / alphas_cumprod).sqrt(),
            "sqrt_recipm1_alphas_cumprod": (1 / alphas_cumprod - 1).sqrt(),
            "posterior_variance": posterior_variance,
            # log of the variance with step 0 (variance 0) replaced by step 1, as in DDPM
            "posterior_log_variance_clipped": torch.log(
                torch.cat([posterior_variance[1:2], posterior_variance[1:]])
            ),
            "posterior_mean_coef1": betas * prev.sqrt() / (1 - alphas_cumprod),
            "posterior_mean_coef2": (1 - prev) * (1 - betas).sqrt() / (1 - alphas_cumprod),
        }
        for name, value in tables.items():
            self.register_buffer(name, value.float())

    # ------------------------------------------------------------------ buffers by timestep

    def _extract(self, name: str, t: Tensor, x: Tensor) -> Tensor:
        """``buffer[t]`` shaped ``(B, 1, 1)``; ``t`` must be ``(B,)`` for ``x (B, ...)``."""
        if t.ndim != 1 or t.shape[0] != x.shape[0]:
            raise ShapeError(
                f"timesteps must be one per sample for {name}",
                expected=f"({x.shape[0]},)",
                found=tuple(t.shape),
            )
        table: Tensor = getattr(self, name)
        values = table[t.to(device=table.device, dtype=torch.long)]
        return values.to(device=x.device, dtype=x.dtype).view(-1, *([1] * (x.ndim - 1)))

    def q_sample(self, x_start: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        """``x_t = sqrt(alphas_cumprod) x0 + sqrt(1 - alphas_cumprod) eps`` (DDPM eq. 4)."""
        _same_shape(noise, x_start, "noise")
        return (
            self._extract("sqrt_alphas_cumprod", t, x_start) * x_start
            + self._extract("sqrt_one_minus_alphas_cumprod", t, x_start) * noise
        )

    def predict_x0(self, model_output: Tensor, x_t: Tensor, t: Tensor) -> Tensor:
        """x0 implied by an eps, x0 or v prediction."""
        _same_shape(model_output, x_t, "model output")
        if self.prediction == "x0":
            return model_output
        if self.prediction == "eps":
            return (
                self._extract("sqrt_recip_alphas_cumprod", t, x_t) * x_t
                - self._extract("sqrt_recipm1_alphas_cumprod", t, x_t) * model_output
            )
        return (  # v: x0 = sqrt(a) x_t - sqrt(1 - a) v
            self._extract("sqrt_alphas_cumprod", t, x_t) * x_t
            - self._extract("sqrt_one_minus_alphas_cumprod", t, x_t) * model_output
        )

    def predict_eps(self, x_t: Tensor, t: Tensor, x_start: Tensor) -> Tensor:
        """eps implied by x_t and an x0 estimate: ``(x_t / sqrt(a) - x0) / sqrt(1/a - 1)``."""
        return (self._extract("sqrt_recip_alphas_cumprod", t, x_t) * x_t - x_start) / self._extract(
            "sqrt_recipm1_alphas_cumprod", t, x_t
        )

    def velocity(self, x_start: Tensor, noise: Tensor, t: Tensor) -> Tensor:
        """The v target: ``sqrt(a) eps - sqrt(1 - a) x0``."""
        return (
            self._extract("sqrt_alphas_cumprod", t, x_start) * noise
            - self._extract("sqrt_one_minus_alphas_cumprod", t, x_start) * x_start
        )

    def q_posterior_mean_variance(
        self, x_start: Tensor, x_t: Tensor, t: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Mean, variance and clipped log variance of ``q(x_{t-1} | x_t, x0)`` (DDPM eq. 7)."""
        mean = (
            self._extract("posterior_mean_coef1", t, x_t) * x_start
            + self._extract("posterior_mean_coef2", t, x_t) * x_t
        )
        return (
            mean,
            self._extract("posterior_variance", t, x_t),
            self._extract("posterior_log_variance_clipped", t, x_t),
        )

    # ------------------------------------------------------------------ training

    def training_losses(
        self,
        model: Denoiser,
        x_start: Tensor,
        t: Tensor,
        noise: Tensor,
        audio: Tensor | None,
        context: Tensor | None = None,
    ) -> LossTerms:
        """MSE between ``model(q_sample(x_start, t, noise), t, audio, context)`` and the target."""
        x_t = self.q_sample(x_start, t, noise)
        out = model(x_t, t, audio, context).float()
        _same_shape(out, x_start, "model output")
        if self.prediction == "eps":
            target = noise
        elif self.prediction == "x0":
            target = x_start
        else:
            target = self.velocity(x_start, noise, t)
        per_sample = (out - target.float()).square().mean(dim=tuple(range(1, out.ndim)))
        loss = per_sample.mean()
        x0_pred = self.predict_x0(out, x_t.float(), t)
        return LossTerms(loss, loss.detach(), x0_pred, per_sample)

    # ------------------------------------------------------------------ one reverse step

    def ddim_step(
        self,
        model_output: Tensor,
        x_t: Tensor,
        t: int,
        t_prev: int,
        *,
        eta: float,
        noise: Tensor | None = None,
        clip: Clip | None = None,
    ) -> DDIMStep:
        """One DDIM update from step ``t`` to ``t_prev`` (``-1`` = clean; DDIM eq. 12).

        ``x_prev = sqrt(a_prev) x0 + sqrt(1 - a_prev - sigma^2) eps + sigma z`` with
        ``sigma = eta sqrt((1 - a_prev) / (1 - a_t)) sqrt(1 - a_t / a_prev)``. With ``eta = 1`` and
        ``t_prev = t - 1`` this is the DDPM posterior: mean ``coef1 x0 + coef2 x_t``, variance
        ``posterior_variance``. After clipping x0, eps is recomputed from x_t and the clipped x0
        so that the update stays on the line through them.
        """
        a_t = self._alphas_cumprod64[t]
        a_prev = self._alphas_cumprod64[t_prev] if t_prev >= 0 else 1.0
        sa, s1a = math.sqrt(a_t), math.sqrt(1 - a_t)
        x0 = self._x0(model_output, x_t, sa, s1a)
        if clip is not None:
            x0 = clip(x0)
        sigma = eta * math.sqrt((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev))
        direction = math.sqrt(max(1 - a_prev - sigma**2, 0.0))
        # eps = (x_t - sa x0) / s1a (the eps of x_t and the possibly clipped x0) substituted:
        # x_prev = (sqrt(a_prev) - direction sa / s1a) x0 + (direction / s1a) x_t; both
        # coefficients are at most 1 in size, and it costs two passes over the batch.
        x_prev = torch.mul(x0, math.sqrt(a_prev) - direction * sa / s1a)
        x_prev.add_(x_t, alpha=direction / s1a)
        if sigma > 0:
            if noise is None:
                raise ShapeError("eta > 0 needs a noise tensor", expected=tuple(x_t.shape))
            _same_shape(noise, x_t, "noise")
            x_prev.add_(noise, alpha=sigma)
        return DDIMStep(x_prev, x0, sigma)

    def _x0(self, out: Tensor, x_t: Tensor, sa: float, s1a: float) -> Tensor:
        """x0 implied by the model output at ``sqrt(alphas_cumprod) = sa``."""
        _same_shape(out, x_t, "model output")
        if self.prediction == "eps":  # x0 = (x_t - s1a eps) / sa
            return torch.mul(x_t, 1 / sa).add_(out, alpha=-s1a / sa)
        if self.prediction == "x0":
            return out
        return torch.mul(x_t, sa).add_(out, alpha=-s1a)  # v: x0 = sa x_t - s1a v

    # ------------------------------------------------------------------ samplers

    def ddim_sample(
        self,
        model: Denoiser,
        shape: Sequence[int],
        *,
        audio: Tensor | None,
        generators: list[torch.Generator],
        steps: int,
        eta: float,
        guidance_scale: float,
        clip: Clip | None,
        context: Tensor | None = None,
        inpaint: tuple[Tensor, Tensor] | None = None,
        precision: torch.dtype | None = None,
    ) -> Tensor:
        """DDIM samples ``shape = (N, C, T)`` in normalised units, one generator per candidate.

        ``audio`` is ``(N or 1, D, T)`` or None (unconditional); ``inpaint = (known x0 (N or 1,
        C, T), mask (N or 1, 1 or C, T))``: after every step the masked part of x is replaced by
        ``q_sample(known, t_prev)`` (by ``known`` itself at the end). ``precision`` (float32,
        bfloat16, float16) autocasts the denoiser only; None leaves the caller's autocast as is.
        Timesteps follow ``diffusion.timestep_spacing``.
        """
        schedule = ddim_timesteps(self.num_timesteps, steps, self.config.timestep_spacing)
        pairs = list(zip(schedule, [*schedule[1:], -1], strict=True))
        inputs = SampleInputs(audio, generators, guidance_scale, clip, context, inpaint, precision)
        return self._sample_loop(model, shape, pairs, eta, inputs)

    def ddpm_sample(
        self,
        model: Denoiser,
        shape: Sequence[int],
        *,
        audio: Tensor | None,
        generators: list[torch.Generator],
        guidance_scale: float,
        clip: Clip | None,
        context: Tensor | None = None,
        inpaint: tuple[Tensor, Tensor] | None = None,
        precision: torch.dtype | None = None,
    ) -> Tensor:
        """The full DDPM reverse process: :meth:`ddim_step` with ``eta = 1`` over every step."""
        pairs = [(t, t - 1) for t in reversed(range(self.num_timesteps))]
        inputs = SampleInputs(audio, generators, guidance_scale, clip, context, inpaint, precision)
        return self._sample_loop(model, shape, pairs, 1.0, inputs)

    def _sample_loop(
        self,
        model: Denoiser,
        shape: Sequence[int],
        pairs: list[tuple[int, int]],
        eta: float,
        inputs: SampleInputs,
    ) -> Tensor:
        """The reverse loop over ``(t, t_prev)`` pairs; returns a normal (non-inference) tensor."""
        n = _check_shape(shape, inputs.generators)
        betas = cast(Tensor, self.betas)
        device = betas.device if inputs.audio is None else inputs.audio.device
        with torch.inference_mode():
            noise = CandidateNoise(inputs.generators, tuple(shape[1:]), device)
            guide = Guidance(
                model, inputs.audio, inputs.context, inputs.guidance_scale, n, inputs.precision
            )
            known = (
                None if inputs.inpaint is None else _check_inpaint(inputs.inpaint, shape, device)
            )
            x = noise.draw()  # x_T, candidate k from generator k
            if known is not None:
                x = self._impose(x, known, pairs[0][0], noise)
            for t, t_prev in pairs:
                out = guide(x, t)
                step_noise = noise.draw() if eta > 0 and t_prev >= 0 else None
                x = self.ddim_step(
                    out, x, t, t_prev, eta=eta, noise=step_noise, clip=inputs.clip
                ).prev_sample
                if known is not None:
                    x = self._impose(x, known, t_prev, noise)
        return x.clone()  # outside inference mode: usable in autograd later (refinement)

    def _impose(self, x: Tensor, known: tuple[Tensor, Tensor], t: int, noise: CandidateNoise):
        """Replace the masked part of ``x`` by the known values noised to step ``t``."""
        values, mask = known
        if t >= 0:
            a = self._alphas_cumprod64[t]
            values = math.sqrt(a) * values + math.sqrt(1 - a) * noise.draw()
        return torch.lerp(x, values, mask)


class CandidateNoise:
    """Gaussian draws for N candidates, candidate k from its own generator only.

    Each candidate's ``(1, C, T)`` block is drawn on its generator's device and moved to the
    sampling device, so candidate k's noise is the same alone or among N, and the same on CPU
    and GPU when the generators are CPU generators.
    """

    def __init__(self, generators: list[torch.Generator], shape: tuple[int, ...], device) -> None:
        self.generators = generators
        self.shape = (1, *shape)
        self.device = torch.device(device)

    def draw(self) -> Tensor:
        parts = [torch.randn(self.shape, generator=g, device=g.device) for g in self.generators]
        return torch.cat(parts).to(self.device)


class Guidance:
    """Classifier-free guidance, one batched forward over ``[cond, uncond]`` (paper 9.4).

    ``uncond + w (cond - uncond)``; the unconditional half has zero audio and the same context.
    With ``w = 1`` or no audio, one plain forward.
    """

    def __init__(
        self,
        model: Denoiser,
        audio: Tensor | None,
        context: Tensor | None,
        scale: float,
        n: int,
        precision: torch.dtype | None,
    ) -> None:
        self.model, self.scale, self.n = model, float(scale), n
        self.autocast = precision_context(precision, audio)
        self.guided = audio is not None and self.scale != 1.0
        audio = None if audio is None else _expand(audio, n, "audio")
        context = None if context is None else _expand(context, n, "context")
        if audio is not None and self.guided:
            audio = torch.cat([audio, torch.zeros_like(audio)])
            context = None if context is None else torch.cat([context, context])
        self.audio, self.context = audio, context

    def __call__(self, x: Tensor, t: int) -> Tensor:
        x_in = torch.cat([x, x]) if self.guided else x
        t_in = torch.full((x_in.shape[0],), t, dtype=torch.long, device=x.device)
        with self.autocast:
            out = self.model(x_in, t_in, self.audio, self.context)
        out = out.float()
        if not self.guided:
            return out
        cond, uncond = out.chunk(2)
        return torch.lerp(uncond, cond, self.scale)  # uncond + w (cond - uncond), one pass


def guided_prediction(
    model: Denoiser,
    x: Tensor,
    t: int,
    audio: Tensor | None,
    guidance_scale: float,
    context: Tensor | None = None,
) -> Tensor:
    """One guided denoiser evaluation at step ``t`` (what the samplers call at every step)."""
    with torch.inference_mode():
        return Guidance(model, audio, context, guidance_scale, x.shape[0], None)(x, t)


def precision_context(
    precision: torch.dtype | None, like: Tensor | None
) -> contextlib.AbstractContextManager:
    """Autocast to ``precision`` on the device of ``like`` (CPU when None); None leaves the
    caller's setting. The dtype comes from :func:`cc_motiongen.device.resolve_precision`, which
    has already refused what the device cannot compute natively."""
    if precision is None:
        return contextlib.nullcontext()
    return autocast(precision, "cpu" if like is None else like.device.type)


# ---------------------------------------------------------------------- physical clipping


class PhysicalClip:
    """x0 clipping in physical units (paper 9.5) for normalised ``(B, 25, T)`` estimates.

    The estimate is de-normalised with the data's statistics, clamped per channel to
    ``[low, high]`` and normalised again. Because normalisation is affine and increasing per
    channel, that equals one clamp in normalised units at ``(low - mean) / std`` and
    ``(high - mean) / std``, which is how it is computed (and values inside stay bit-exact).
    """

    def __init__(self, motion_mean, motion_std, low, high) -> None:
        mean, std = _channel_vector(motion_mean), _channel_vector(motion_std)
        low, high = _channel_vector(low), _channel_vector(high)
        if not mean.shape == std.shape == low.shape == high.shape:
            raise ShapeError(
                "PhysicalClip needs one mean, std, low and high per channel",
                found=[tuple(v.shape) for v in (mean, std, low, high)],
            )
        if not torch.all(low < high):
            raise ConfigError(
                "clip bounds must have low < high on every channel",
                found=(low.tolist(), high.tolist()),
            )
        std = std.clamp(min=torch.finfo(torch.float32).tiny)
        self.low_norm = ((low - mean) / std).float()  # (C,)
        self.high_norm = ((high - mean) / std).float()
        self._cache: dict[tuple[torch.device, torch.dtype], tuple[Tensor, Tensor]] = {}

    def __call__(self, x0: Tensor) -> Tensor:
        if x0.ndim != 3 or x0.shape[1] != self.low_norm.shape[0]:
            raise ShapeError(
                "PhysicalClip expects (B, C, T) normalised motion",
                expected=f"(B, {self.low_norm.shape[0]}, T)",
                found=tuple(x0.shape),
            )
        key = (x0.device, x0.dtype)
        if key not in self._cache:
            self._cache[key] = (
                self.low_norm.to(x0.device, x0.dtype)[:, None],
                self.high_norm.to(x0.device, x0.dtype)[:, None],
            )
        low, high = self._cache[key]
        return torch.clamp(x0, low, high)


def sanity_bounds(
    sanity: SanityConfig, max_abs: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Physical per-channel bounds ``(low (25,), high (25,))`` of the sanity checker.

    Every channel is within ``max_abs`` (default ``sanity.max_abs``; pass ``settings.clip_value``
    for a tighter clamp); quaternion components within ``1 + quat_norm_tol`` (a unit quaternion's
    components lie in [-1, 1]); phase within ``[-phase_tol, 1 + phase_tol]``.
    """
    bound = sanity.max_abs if max_abs is None else float(max_abs)
    high = np.full(MotionDim.CHANNELS, bound, dtype=np.float32)
    low = -high
    quat = min(bound, 1.0 + sanity.quat_norm_tol)
    low[MotionDim.QUATERNION], high[MotionDim.QUATERNION] = -quat, quat
    low[MotionDim.PHASE] = max(-bound, -sanity.phase_tol)
    high[MotionDim.PHASE] = min(bound, 1.0 + sanity.phase_tol)
    return low, high


# ---------------------------------------------------------------------- checks


def _same_shape(x: Tensor, like: Tensor, name: str) -> None:
    if x.shape != like.shape:
        raise ShapeError(
            f"{name} must have the sample's shape", expected=tuple(like.shape), found=tuple(x.shape)
        )


def _check_shape(shape: Sequence[int], generators: list[torch.Generator]) -> int:
    if len(shape) != 3:
        raise ShapeError("sample shape must be (N, C, T)", expected="(N, C, T)", found=shape)
    if len(generators) != shape[0]:
        raise ShapeError(
            "one torch.Generator per candidate", expected=shape[0], found=len(generators)
        )
    return int(shape[0])


def _expand(x: Tensor, n: int, name: str) -> Tensor:
    if x.shape[0] not in (1, n):
        raise ShapeError(
            f"{name} batch must be 1 or the candidate count",
            expected=f"1 or {n}",
            found=tuple(x.shape),
        )
    return x.expand(n, *x.shape[1:])


def _check_inpaint(
    inpaint: tuple[Tensor, Tensor], shape: Sequence[int], device: torch.device
) -> tuple[Tensor, Tensor]:
    values, mask = inpaint
    n, c, frames = shape
    values = _expand(values.to(device), n, "inpaint values")
    if tuple(values.shape) != (n, c, frames):
        raise ShapeError(
            "inpaint values must be (N, C, T)", expected=(n, c, frames), found=tuple(values.shape)
        )
    mask = _expand(mask.to(device), n, "inpaint mask")
    if mask.ndim != 3 or mask.shape[1] not in (1, c) or mask.shape[2] != frames:
        raise ShapeError(
            "inpaint mask must be (N, 1 or C, T)",
            expected=f"({n}, 1|{c}, {frames})",
            found=tuple(mask.shape),
        )
    return values.float(), mask.float().expand(n, c, frames)


def _channel_vector(x) -> Tensor:
    vec = torch.as_tensor(np.asarray(x, dtype=np.float64) if not torch.is_tensor(x) else x)
    return vec.to(torch.float64).reshape(-1)
