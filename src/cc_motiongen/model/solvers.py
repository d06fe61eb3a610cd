"""Reverse-process solvers with one signature, as k-diffusion's samplers share one.

A solver is ``solver(model, x, alphas_cumprod, pairs, hooks) -> x0``:

* ``model(x (N, C, T), t) -> x0 (N, C, T)`` is the data-prediction wrapper the diffusion builds
  around the denoiser: classifier-free guidance (``guidance.py``), the eps/x0/v conversion
  (``GaussianDiffusion.predict_x0``) and the in-loop clip (the x0 clamp, then the contract
  projection), so every solver sees its x0 estimates exactly as DDIM does;
* ``alphas_cumprod`` the training schedule as float64 scalars, ``pairs`` the descending
  ``(t, t_prev)`` steps (``t_prev = -1``: clean);
* ``hooks`` the step noise (candidate k from generator k) and the inpainting that replaces the
  known part of x after every step (song continuity).

Solvers: ``ddim`` (DDIM eq. 12 with ``eta``; ``eta = 1`` over every step is the DDPM posterior)
and ``dpmpp_2m`` (DPM-Solver++ 2M, Lu et al. 2022, multistep on the x0 estimates: first order at
the first and the last step, second order in between, as diffusers'
``DPMSolverMultistepScheduler`` with ``final_sigmas_type="zero"``; tests/model/test_solvers.py
checks it against that scheduler to 1e-5). With ``alpha = sqrt(a)``, ``sigma = sqrt(1 - a)``,
``lambda = log(alpha / sigma)`` and ``h = lambda_next - lambda``, its step is
``x_next = (sigma_next / sigma) x + alpha_next (1 - e^-h) (D0 + D1 / 2)`` with ``D0 = m0`` and
``D1 = (m0 - m1) / r``, ``r = h_prev / h`` (``m`` the last two x0 estimates). Its first-order
step equals DDIM with ``eta = 0``. Step coefficients are float64 Python scalars.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch import Tensor

from cc_motiongen.errors import ConfigError, ShapeError

X0Model = Callable[[Tensor, int], Tensor]  # x (N, C, T), step t -> clipped x0 (N, C, T) float32


class SolverHooks(NamedTuple):
    """What a solver needs beside the model and the schedule."""

    eta: float  # DDIM's stochasticity; the ODE solvers need 0
    noise: Callable[[], Tensor]  # a fresh (N, C, T) standard normal, candidate k from generator k
    impose: Callable[[Tensor, int], Tensor] | None  # (x, t_prev) -> x with the known part noised


Pairs = Sequence[tuple[int, int]]  # descending (t, t_prev), t_prev = -1 the clean sample
Solver = Callable[[X0Model, Tensor, Sequence[float], Pairs, SolverHooks], Tensor]


def ddim_update(
    x0: Tensor, x_t: Tensor, a_t: float, a_prev: float, eta: float, noise: Tensor | None
) -> tuple[Tensor, float]:
    """One DDIM update of ``x_t`` with the (clipped) estimate ``x0``; returns ``(x_prev, sigma)``.

    ``x_prev = sqrt(a_prev) x0 + sqrt(1 - a_prev - sigma^2) eps + sigma z`` with
    ``sigma = eta sqrt((1 - a_prev) / (1 - a_t)) sqrt(1 - a_t / a_prev)`` and eps recomputed from
    x_t and x0, so that the update stays on the line through them.
    """
    sa, s1a = math.sqrt(a_t), math.sqrt(1 - a_t)
    sigma = eta * math.sqrt((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev))
    direction = math.sqrt(max(1 - a_prev - sigma**2, 0.0))
    # eps = (x_t - sa x0) / s1a substituted: x_prev = (sqrt(a_prev) - direction sa / s1a) x0 +
    # (direction / s1a) x_t; both coefficients are at most 1 in size, two passes over the batch.
    x_prev = torch.mul(x0, math.sqrt(a_prev) - direction * sa / s1a)
    x_prev.add_(x_t, alpha=direction / s1a)
    if sigma > 0:
        if noise is None:
            raise ShapeError("eta > 0 needs a noise tensor", expected=tuple(x_t.shape))
        if noise.shape != x_t.shape:
            raise ShapeError(
                "noise must have the sample's shape",
                expected=tuple(x_t.shape),
                found=tuple(noise.shape),
            )
        x_prev.add_(noise, alpha=sigma)
    return x_prev, sigma


def ddim(
    model: X0Model,
    x: Tensor,
    alphas_cumprod: Sequence[float],
    pairs: Pairs,
    hooks: SolverHooks,
) -> Tensor:
    """DDIM over ``pairs``: one model call and one :func:`ddim_update` per step."""
    for t, t_prev in pairs:
        x0 = model(x, t)
        noise = hooks.noise() if hooks.eta > 0 and t_prev >= 0 else None
        a_prev = alphas_cumprod[t_prev] if t_prev >= 0 else 1.0
        x, _ = ddim_update(x0, x, alphas_cumprod[t], a_prev, hooks.eta, noise)
        if hooks.impose is not None:
            x = hooks.impose(x, t_prev)
    return x


def dpmpp_2m(
    model: X0Model,
    x: Tensor,
    alphas_cumprod: Sequence[float],
    pairs: Pairs,
    hooks: SolverHooks,
) -> Tensor:
    """DPM-Solver++ 2M over ``pairs`` (deterministic: ``eta`` must be 0)."""
    _deterministic(hooks.eta, "dpmpp_2m")
    previous: tuple[Tensor, float] | None = None  # (x0 estimate, lambda) of the last step
    for i, (t, t_prev) in enumerate(pairs):
        m0 = model(x, t)
        alpha, sigma = _alpha_sigma(alphas_cumprod, t)
        lam = math.log(alpha / sigma)
        if t_prev < 0:  # to the clean sample (sigma 0, h infinite): first order gives x0
            x = m0
        else:
            alpha_n, sigma_n = _alpha_sigma(alphas_cumprod, t_prev)
            h = math.log(alpha_n / sigma_n) - lam
            c = alpha_n * -math.expm1(-h)  # alpha_next (1 - e^-h)
            x_next = torch.mul(x, sigma_n / sigma)
            if previous is None or i == len(pairs) - 1:
                x_next.add_(m0, alpha=c)
            else:
                r = (lam - previous[1]) / h
                x_next.add_(m0, alpha=c * (1 + 0.5 / r))
                x_next.add_(previous[0], alpha=-c * 0.5 / r)
            x = x_next
        previous = (m0, lam)
        if hooks.impose is not None:
            x = hooks.impose(x, t_prev)
    return x


SOLVERS: dict[str, Solver] = {"ddim": ddim, "dpmpp_2m": dpmpp_2m}


def get_solver(name: str) -> Solver:
    """The solver named ``name`` (``sampling.solver``); a typed error names the choices."""
    if name not in SOLVERS:
        raise ConfigError(
            "unknown solver", key="sampling.solver", expected=tuple(SOLVERS), found=name
        )
    return SOLVERS[name]


def _alpha_sigma(alphas_cumprod: Sequence[float], t: int) -> tuple[float, float]:
    a = alphas_cumprod[t]
    return math.sqrt(a), math.sqrt(1 - a)


def _deterministic(eta: float, name: str) -> None:
    if eta != 0:
        raise ConfigError(
            f"{name} is a deterministic solver", key="sampling.eta", expected=0.0, found=eta
        )
