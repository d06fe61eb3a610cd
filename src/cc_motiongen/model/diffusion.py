"""Gaussian diffusion as a scheduler: schedules, q_sample, the loss, the sampling loop.

DDPM: Ho et al. 2020; DDIM: Song et al. 2021; the cosine schedule: Nichol & Dhariwal 2021.

Notation (one name per concept, as in DDPM/DDIM and improved-diffusion): ``x_start`` is the clean
motion x0, ``x_t`` the noised sample at step t, ``eps`` the Gaussian noise, ``alphas_cumprod`` the
cumulative product of ``1 - betas``; ``v = sqrt(alphas_cumprod) eps - sqrt(1 - alphas_cumprod) x0``.

* Schedules are computed in float64 and stored as float32 buffers named like the formulas;
  the sampler reads its per-step scalars from the float64 values.
* ``training_losses`` is the MSE of the model output against the eps, x0 or v target;
  :meth:`GaussianDiffusion.predict_x0` is the one conversion of a model output to x0.
* :meth:`GaussianDiffusion.sample` is the one sampling loop. Its DDIM update
  (``solvers.ddim_update``) with ``eta = 1`` over every training step is the full DDPM reverse
  process, each step the DDPM posterior ``q(x_{t-1} | x_t, x0)`` (tested against the posterior
  and against diffusers' schedulers).
* The sampling loop evaluates the denoiser through classifier-free guidance (``guidance.py``),
  clamps each x0 estimate with the clamp it is given (``clamp.py``) and hands that
  x0 model to a solver (``solvers.py``: DDIM, DPM-Solver++ 2M), inpainting after every step.
* Randomness is an argument: one ``torch.Generator`` per candidate draws that candidate's noise.

The denoiser is always an argument, never an attribute, as the model argument of
improved-diffusion's ``p_mean_variance(model, x, t)`` (Nichol & Dhariwal 2021).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, cast

import numpy as np
import torch
from torch import Tensor, nn

from cc_motiongen.config import DiffusionConfig
from cc_motiongen.device import precision_context
from cc_motiongen.errors import ConfigError, ShapeError
from cc_motiongen.model.clamp import Clip
from cc_motiongen.model.guidance import Denoiser, Guidance, Scale, expand_batch
from cc_motiongen.model.noise import CandidateNoise, check_sample_shape
from cc_motiongen.model.solvers import Solver, SolverHooks, get_solver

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
    """What a sampler call is conditioned on, as passed to :meth:`GaussianDiffusion.sample`."""

    audio: Tensor | None
    generators: list[torch.Generator]
    guidance_scale: Scale  # one, or one per channel (C,)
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


class GaussianDiffusion(nn.Module):
    """Schedule buffers plus the loss and samplers; the denoiser is passed to each method."""

    def __init__(self, config: DiffusionConfig) -> None:
        super().__init__()
        self.config = config
        self.num_timesteps = config.timesteps
        self.prediction = config.prediction
        betas = make_betas(config)  # float64 throughout, stored float32
        alphas_cumprod = torch.cumprod(1 - betas, dim=0)
        self._alphas_cumprod64 = alphas_cumprod.tolist()  # per-step scalars of the sampler
        tables = {
            "betas": betas,
            "alphas_cumprod": alphas_cumprod,
            "sqrt_alphas_cumprod": alphas_cumprod.sqrt(),
            "sqrt_one_minus_alphas_cumprod": (1 - alphas_cumprod).sqrt(),
            "sqrt_recip_alphas_cumprod": (1 / alphas_cumprod).sqrt(),
            "sqrt_recipm1_alphas_cumprod": (1 / alphas_cumprod - 1).sqrt(),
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
        """x0 implied by an eps, x0 or v prediction at steps ``t (B,)`` (loss and sampler alike)."""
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

    def velocity(self, x_start: Tensor, noise: Tensor, t: Tensor) -> Tensor:
        """The v target: ``sqrt(a) eps - sqrt(1 - a) x0``."""
        return (
            self._extract("sqrt_alphas_cumprod", t, x_start) * noise
            - self._extract("sqrt_one_minus_alphas_cumprod", t, x_start) * x_start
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

    # ------------------------------------------------------------------ the sampler

    def sample(
        self,
        model: Denoiser,
        shape: Sequence[int],
        *,
        audio: Tensor | None,
        generators: list[torch.Generator],
        steps: int,
        eta: float,
        guidance_scale: Scale,
        clip: Clip | None,
        context: Tensor | None = None,
        inpaint: tuple[Tensor, Tensor] | None = None,
        precision: torch.dtype | None = None,
        solver: str = "ddim",
    ) -> Tensor:
        """Samples ``shape = (N, C, T)`` in normalised units, one generator per candidate, by
        ``solver`` (``model/solvers.py``: ``ddim``, ``dpmpp_2m``) over ``steps`` DDIM timesteps.

        ``audio`` is ``(N or 1, D, T)`` or None (unconditional); ``guidance_scale`` one number
        or one per channel ``(C,)`` (:class:`~cc_motiongen.model.guidance.Guidance`);
        ``inpaint = (known x0 (N or 1, C, T), mask (N or 1, 1 or C, T))``: after every step the
        masked part of x is replaced by ``q_sample(known, t_prev)`` (by ``known`` itself at the
        end). ``precision`` (float32, bfloat16, float16) autocasts the denoiser only; None
        leaves the caller's autocast as is.
        Timesteps follow ``diffusion.timestep_spacing``.
        """
        update = get_solver(solver)
        schedule = ddim_timesteps(self.num_timesteps, steps, self.config.timestep_spacing)
        pairs = list(zip(schedule, [*schedule[1:], -1], strict=True))
        inputs = SampleInputs(audio, generators, guidance_scale, clip, context, inpaint, precision)
        return self._sample_loop(model, shape, pairs, eta, inputs, update)

    def with_spacing(self, user: DiffusionConfig) -> GaussianDiffusion:
        """Itself, or a copy on ``user``'s timesteps where ``user`` sets ``timestep_spacing``
        (a sampling choice: training never reads it)."""
        if "timestep_spacing" not in user.model_fields_set:
            return self
        config = self.config.model_copy(update={"timestep_spacing": user.timestep_spacing})
        return GaussianDiffusion(config).to(cast(Tensor, self.betas).device)

    def _sample_loop(
        self,
        model: Denoiser,
        shape: Sequence[int],
        pairs: list[tuple[int, int]],
        eta: float,
        inputs: SampleInputs,
        update: Solver,
    ) -> Tensor:
        """The reverse loop over ``(t, t_prev)`` pairs; returns a normal (non-inference) tensor."""
        n = check_sample_shape(shape, inputs.generators)
        betas = cast(Tensor, self.betas)
        device = betas.device if inputs.audio is None else inputs.audio.device
        with torch.inference_mode():
            noise = CandidateNoise(inputs.generators, tuple(shape[1:]), device)
            autocast = precision_context(inputs.precision, inputs.audio)  # the denoiser only
            guide = Guidance(
                model, inputs.audio, inputs.context, inputs.guidance_scale, n, autocast
            )
            known = (
                None if inputs.inpaint is None else _check_inpaint(inputs.inpaint, shape, device)
            )

            def x0_model(x: Tensor, t: int) -> Tensor:  # guidance, eps/x0/v -> x0, the clip
                steps = torch.full((n,), t, dtype=torch.long, device=x.device)
                x0 = self.predict_x0(guide(x, t), x, steps)
                return x0 if inputs.clip is None else inputs.clip(x0)

            def impose(x: Tensor, t: int) -> Tensor:
                return self._impose(x, cast(tuple[Tensor, Tensor], known), t, noise)

            x = noise.draw()  # x_T, candidate k from generator k
            if known is not None:
                x = impose(x, pairs[0][0])
            hooks = SolverHooks(eta, noise.draw, None if known is None else impose)
            x = update(x0_model, x, self._alphas_cumprod64, pairs, hooks)
        return x.clone()  # outside inference mode: usable in autograd later (refinement)

    def _impose(
        self, x: Tensor, known: tuple[Tensor, Tensor], t: int, noise: CandidateNoise
    ) -> Tensor:
        """Replace the masked part of ``x`` by the known values noised to step ``t``."""
        values, mask = known
        if t >= 0:
            a = self._alphas_cumprod64[t]
            values = math.sqrt(a) * values + math.sqrt(1 - a) * noise.draw()
        return torch.lerp(x, values, mask)


# ---------------------------------------------------------------------- checks


def _same_shape(x: Tensor, like: Tensor, name: str) -> None:
    if x.shape != like.shape:
        raise ShapeError(
            f"{name} must have the sample's shape", expected=tuple(like.shape), found=tuple(x.shape)
        )


def _check_inpaint(
    inpaint: tuple[Tensor, Tensor], shape: Sequence[int], device: torch.device
) -> tuple[Tensor, Tensor]:
    values, mask = inpaint
    n, c, frames = shape
    values = expand_batch(values.to(device), n, "inpaint values")
    if tuple(values.shape) != (n, c, frames):
        raise ShapeError(
            "inpaint values must be (N, C, T)", expected=(n, c, frames), found=tuple(values.shape)
        )
    mask = expand_batch(mask.to(device), n, "inpaint mask")
    if mask.ndim != 3 or mask.shape[1] not in (1, c) or mask.shape[2] != frames:
        raise ShapeError(
            "inpaint mask must be (N, 1 or C, T)",
            expected=f"({n}, 1|{c}, {frames})",
            found=tuple(mask.shape),
        )
    return values.float(), mask.float().expand(n, c, frames)
