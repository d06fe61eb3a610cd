"""Parity with diffusers' schedulers, an independent reference: the same betas give the same
DDPM posterior step (DDPMScheduler) and DDIM step (DDIMScheduler, eta 0 and 1, same noise)."""

from __future__ import annotations

import pytest
import torch

from diffusion_reference import ddim_step

diffusers = pytest.importorskip("diffusers")

from cc_motiongen.config import DiffusionConfig  # noqa: E402
from cc_motiongen.model.diffusion import (  # noqa: E402
    GaussianDiffusion,
    ddim_timesteps,
    make_betas,
)

SHAPE = (2, 25, 16)
SCHEDULES = {"linear": "linear", "cosine": "squaredcos_cap_v2"}  # ours -> diffusers' name
PREDICTIONS = {"eps": "epsilon", "x0": "sample", "v": "v_prediction"}
TOL = dict(rtol=1e-5, atol=1e-5)


def ours(schedule: str, prediction: str, spacing: str = "leading") -> GaussianDiffusion:
    config = DiffusionConfig(schedule=schedule, prediction=prediction, timestep_spacing=spacing)
    return GaussianDiffusion(config)


def scheduler_kwargs(schedule: str, prediction: str) -> dict[str, object]:
    return dict(
        num_train_timesteps=1000, beta_start=1e-4, beta_end=0.02,
        beta_schedule=SCHEDULES[schedule], prediction_type=PREDICTIONS[prediction],
        clip_sample=False,
    )  # fmt: skip


def float64_schedule(sched, d: GaussianDiffusion):
    """Give the scheduler our float64 schedule: both then compute their step coefficients in
    float64 (diffusers keeps float32 tables, whose rounding alone exceeds 1e-5 where
    ``1 - alphas_cumprod_prev`` cancels, e.g. at t = 1)."""
    betas = make_betas(d.config)
    sched.betas, sched.alphas = betas, 1 - betas
    sched.alphas_cumprod = torch.cumprod(1 - betas, dim=0)
    return sched


def sample_and_output(seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(SHAPE, generator=g), torch.randn(SHAPE, generator=g)


@pytest.mark.parametrize("schedule", SCHEDULES)
def test_alphas_cumprod_match(schedule: str) -> None:
    sched = diffusers.DDPMScheduler(**scheduler_kwargs(schedule, "eps"))
    torch.testing.assert_close(ours(schedule, "eps").alphas_cumprod, sched.alphas_cumprod, **TOL)


@pytest.mark.parametrize("prediction", PREDICTIONS)
@pytest.mark.parametrize("schedule", SCHEDULES)
def test_ddpm_posterior_step_matches_ddpm_scheduler(schedule: str, prediction: str) -> None:
    d = ours(schedule, prediction)
    sched = diffusers.DDPMScheduler(**scheduler_kwargs(schedule, prediction),
                                    variance_type="fixed_small")  # fmt: skip
    sched = float64_schedule(sched, d)
    for t in (999, 500, 37, 1, 0):
        x_t, out = sample_and_output(t)
        expected = sched.step(out, t, x_t, generator=torch.Generator().manual_seed(t)).prev_sample
        noise = torch.randn(SHAPE, generator=torch.Generator().manual_seed(t))
        got, _ = ddim_step(d, out, x_t, t, t - 1, eta=1.0, noise=noise)
        torch.testing.assert_close(got, expected, **TOL)


@pytest.mark.parametrize("spacing", ["leading", "trailing"])
@pytest.mark.parametrize("eta", [0.0, 1.0])
@pytest.mark.parametrize(("schedule", "prediction"), [("linear", "eps"), ("cosine", "v")])
def test_ddim_steps_match_ddim_scheduler(schedule, prediction, eta, spacing) -> None:
    d = ours(schedule, prediction, spacing)
    sched = diffusers.DDIMScheduler(**scheduler_kwargs(schedule, prediction),
                                    set_alpha_to_one=True, steps_offset=0,
                                    timestep_spacing=spacing)  # fmt: skip
    sched = float64_schedule(sched, d)
    sched.set_timesteps(50)
    timesteps = ddim_timesteps(1000, 50, spacing)
    assert sched.timesteps.tolist() == timesteps
    for i, t in enumerate(timesteps):
        t_prev = timesteps[i + 1] if i + 1 < len(timesteps) else -1
        x_t, out = sample_and_output(1000 + t)
        noise = torch.randn(SHAPE, generator=torch.Generator().manual_seed(t))
        expected = sched.step(out, t, x_t, eta=eta, variance_noise=noise).prev_sample
        got, _ = ddim_step(d, out, x_t, t, t_prev, eta=eta, noise=noise)
        torch.testing.assert_close(got, expected, **TOL)


def test_full_ddim_loop_matches_a_diffusers_loop() -> None:
    """The same analytic model and x_T through both samplers, eta 0, 20 steps."""
    d = ours("linear", "eps")
    sched = diffusers.DDIMScheduler(**scheduler_kwargs("linear", "eps"), set_alpha_to_one=True)
    sched.set_timesteps(20)

    def model(x, t, audio=None, context=None):
        return 0.9 * x + 0.01 * (t.float() / 1000).view(-1, 1, 1)

    got = d.sample(
        model,
        SHAPE,
        audio=None,
        steps=20,
        eta=0.0,
        guidance_scale=1.0,
        clip=None,
        generators=[torch.Generator().manual_seed(k) for k in (0, 1)],
    )
    x = torch.cat([torch.randn((1, *SHAPE[1:]), generator=torch.Generator().manual_seed(k))
                   for k in (0, 1)])  # fmt: skip
    for t in sched.timesteps:
        x = sched.step(model(x, t.repeat(SHAPE[0])), t, x).prev_sample
    torch.testing.assert_close(got, x, **TOL)
