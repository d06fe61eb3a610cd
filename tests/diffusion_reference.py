"""Test-only views of the reverse process, written from the papers' formulas on top of what the
package samples with: one DDIM step (Song et al. 2021, eq. 12) through the solvers' own update,
the DDPM posterior ``q(x_{t-1} | x_t, x0)`` (Ho et al. 2020, eq. 7), the full DDPM reverse
process as the sampler over every training step with ``eta = 1``, and one guided denoiser
evaluation (Ho & Salimans 2022) as the sampling loop makes it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cc_motiongen.model.diffusion import GaussianDiffusion, make_betas
from cc_motiongen.model.guidance import Denoiser, Guidance
from cc_motiongen.model.solvers import ddim_update


def alphas_cumprod64(d: GaussianDiffusion) -> list[float]:
    """The schedule's ``alphas_cumprod`` in float64, as the sampler reads its step scalars."""
    return torch.cumprod(1 - make_betas(d.config), dim=0).tolist()


def ddim_step(
    d: GaussianDiffusion,
    model_output: Tensor,
    x_t: Tensor,
    t: int,
    t_prev: int,
    *,
    eta: float,
    noise: Tensor | None = None,
) -> tuple[Tensor, float]:
    """``(x_prev, sigma)``: one DDIM update from step ``t`` to ``t_prev`` (-1: clean) of a model
    output, converted to x0 by :meth:`GaussianDiffusion.predict_x0`."""
    a = alphas_cumprod64(d)
    steps = torch.full((x_t.shape[0],), t, dtype=torch.long)
    x0 = d.predict_x0(model_output, x_t, steps)
    return ddim_update(x0, x_t, a[t], a[t_prev] if t_prev >= 0 else 1.0, eta, noise)


def posterior(d: GaussianDiffusion, x0: Tensor, x_t: Tensor, t: int) -> tuple[Tensor, float]:
    """Mean and variance of the DDPM posterior ``q(x_{t-1} | x_t, x0)`` at step ``t >= 1``."""
    betas = make_betas(d.config).tolist()
    a = alphas_cumprod64(d)
    beta, a_t, a_prev = betas[t], a[t], a[t - 1]
    coef1 = beta * a_prev**0.5 / (1 - a_t)
    coef2 = (1 - a_prev) * (1 - beta) ** 0.5 / (1 - a_t)
    return coef1 * x0 + coef2 * x_t, beta * (1 - a_prev) / (1 - a_t)


def ddpm_sample(d: GaussianDiffusion, model: Denoiser, shape, **inputs) -> Tensor:
    """The full DDPM reverse process: the DDIM sampler over every training step, ``eta = 1``."""
    return d.sample(model, shape, steps=d.num_timesteps, eta=1.0, **inputs)


def guided_prediction(
    model: Denoiser,
    x: Tensor,
    t: int,
    audio: Tensor | None,
    guidance_scale: float,
    context: Tensor | None = None,
) -> Tensor:
    """One guided denoiser evaluation at step ``t``, as the samplers make at every step."""
    with torch.inference_mode():
        return Guidance(model, audio, context, guidance_scale, x.shape[0])(x, t)
