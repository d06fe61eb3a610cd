"""GaussianDiffusion pinned the way diffusers tests its schedulers: constants, conversions, one
step against the DDPM posterior, reproducibility, full loops with an analytic model against golden
sums, inpainting and the clamp applied in the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from model_fixtures import AUDIO, generators

from cc_motiongen.config import DiffusionConfig, SanityConfig
from cc_motiongen.errors import ConfigError, ShapeError
from cc_motiongen.model.clamp import PhysicalClip, sanity_bounds
from cc_motiongen.model.diffusion import GaussianDiffusion, ddim_timesteps
from cc_motiongen.types import MotionDim
from diffusion_reference import ddim_step, ddpm_sample, posterior

SHAPE = (3, 25, 32)


def analytic_model(x: torch.Tensor, t: torch.Tensor, audio=None, context=None) -> torch.Tensor:
    """The dummy of diffusers' scheduler tests: ``x * t / (t + 1)``, plus an audio term."""
    out = x * (t / (t + 1.0)).view(-1, 1, 1)
    if audio is not None:
        out = out + 0.1 * audio.mean(dim=1, keepdim=True)
    return out


def test_linear_schedule_constants_at_chosen_steps() -> None:
    d = GaussianDiffusion(DiffusionConfig(schedule="linear"))
    assert d.betas[0].item() == pytest.approx(1e-4)
    assert d.betas[-1].item() == pytest.approx(0.02)
    torch.testing.assert_close(
        d.alphas_cumprod[[0, 499, 999]],
        torch.tensor([0.9999, 0.07858724, 4.0358296e-05]),
        rtol=1e-5,
        atol=0,
    )


def test_cosine_schedule_follows_the_squared_cosine() -> None:
    d = GaussianDiffusion(DiffusionConfig(schedule="cosine", cosine_s=0.008))
    t = np.array([0, 250, 500, 750])
    f = lambda u: np.cos((u / 1000 + 0.008) / 1.008 * np.pi / 2) ** 2  # noqa: E731
    np.testing.assert_allclose(d.alphas_cumprod[t].numpy(), f(t + 1) / f(0), rtol=1e-5)
    assert d.betas.max().item() == pytest.approx(0.999)  # capped at the last step


def test_buffers_are_float32_and_named_like_the_formulas() -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=10))
    names = {"betas", "alphas_cumprod", "sqrt_alphas_cumprod", "sqrt_one_minus_alphas_cumprod",
             "sqrt_recip_alphas_cumprod", "sqrt_recipm1_alphas_cumprod"}  # fmt: skip
    buffers = dict(d.named_buffers())
    assert names == set(buffers)
    assert all(b.dtype == torch.float32 and b.shape == (10,) for b in buffers.values())


@pytest.mark.parametrize("prediction", ["eps", "x0", "v"])
def test_q_sample_then_predict_x0_round_trips(prediction: str) -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=100, prediction=prediction))
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(SHAPE, generator=g), torch.randn(SHAPE, generator=g)
    t = torch.tensor([0, 50, 90])  # at the last cosine steps float32 cancellation dominates
    x_t = d.q_sample(x0, t, eps)
    target = {"eps": eps, "x0": x0, "v": d.velocity(x0, eps, t)}[prediction]
    torch.testing.assert_close(d.predict_x0(target, x_t, t), x0, rtol=1e-4, atol=1e-4)


def test_eps_x0_and_v_conversions_agree() -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=100))
    g = torch.Generator().manual_seed(1)
    x0, eps = torch.randn(SHAPE, generator=g), torch.randn(SHAPE, generator=g)
    t = torch.tensor([10, 40, 80])
    x_t = d.q_sample(x0, t, eps)
    a = d.alphas_cumprod[t].view(-1, 1, 1)
    torch.testing.assert_close(
        (x_t / a.sqrt() - x0) / (1 / a - 1).sqrt(), eps, rtol=1e-4, atol=1e-4
    )
    v = d.velocity(x0, eps, t)
    torch.testing.assert_close(a.sqrt() * x_t - (1 - a).sqrt() * v, x0, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close((1 - a).sqrt() * x_t + a.sqrt() * v, eps, rtol=1e-5, atol=1e-5)


def test_timesteps_must_match_the_batch() -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=10))
    x = torch.zeros(SHAPE)
    with pytest.raises(ShapeError, match="one per sample"):
        d.q_sample(x, torch.tensor([1, 2]), x)


@pytest.mark.parametrize("prediction", ["eps", "x0", "v"])
def test_ddim_with_eta_one_every_step_is_the_ddpm_posterior(prediction: str) -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=100, schedule="linear", prediction=prediction))
    g = torch.Generator().manual_seed(2)
    x0, eps, z = (torch.randn(SHAPE, generator=g) for _ in range(3))
    for step in (1, 37, 99):
        t = torch.full((SHAPE[0],), step)
        x_t = d.q_sample(x0, t, eps)
        out = {"eps": eps, "x0": x0, "v": d.velocity(x0, eps, t)}[prediction]
        x_prev, sigma = ddim_step(d, out, x_t, step, step - 1, eta=1.0, noise=z)
        mean, var = posterior(d, x0, x_t, step)
        assert sigma**2 == pytest.approx(var, rel=1e-5)
        torch.testing.assert_close(x_prev, mean + var**0.5 * z, rtol=1e-4, atol=1e-5)


def test_ddim_with_eta_zero_adds_no_noise_and_needs_none() -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=100))
    x = torch.randn(SHAPE, generator=torch.Generator().manual_seed(3))
    _, sigma = ddim_step(d, torch.zeros(SHAPE), x, 50, 30, eta=0.0)
    assert sigma == 0.0
    with pytest.raises(ShapeError, match="eta > 0"):
        ddim_step(d, torch.zeros(SHAPE), x, 50, 30, eta=0.5)


def test_training_loss_is_zero_for_an_oracle_and_reports_x0() -> None:
    for prediction in ("eps", "x0", "v"):
        d = GaussianDiffusion(DiffusionConfig(timesteps=100, prediction=prediction))
        g = torch.Generator().manual_seed(4)
        x0, eps = torch.randn(SHAPE, generator=g), torch.randn(SHAPE, generator=g)
        t = torch.tensor([5, 50, 95])
        target = {"eps": eps, "x0": x0, "v": d.velocity(x0, eps, t)}[prediction]
        terms = d.training_losses(lambda *a, target=target: target, x0, t, eps, audio=None)
        assert terms.loss.item() == pytest.approx(0.0, abs=1e-10)
        assert terms.per_sample.shape == (3,)
        torch.testing.assert_close(terms.x0_pred, x0, rtol=1e-4, atol=1e-4)
    wrong = d.training_losses(lambda *a: torch.zeros(SHAPE), x0, t, eps, audio=None)
    assert wrong.loss.item() == pytest.approx(target.square().mean().item(), rel=1e-5)


@pytest.mark.parametrize(("guidance", "eta"), [(1.0, 0.0), (2.5, 1.0)])
def test_candidate_is_bit_identical_alone_or_among_eight(unet, diffusion, guidance, eta) -> None:
    audio = torch.randn(1, AUDIO, 32, generator=torch.Generator().manual_seed(6))

    def draw(seeds: list[int]) -> torch.Tensor:
        return diffusion.sample(
            unet, (len(seeds), 25, 32), audio=audio, generators=generators(seeds), steps=6,
            eta=eta, guidance_scale=guidance, clip=None,
        )  # fmt: skip

    together = draw(list(range(10, 18)))
    for k in (0, 5, 7):
        assert torch.equal(draw([10 + k])[0], together[k])
    assert not torch.equal(together[0], together[1])


def test_samples_leave_inference_mode_and_build_no_graph(unet, diffusion) -> None:
    x = diffusion.sample(
        unet, (2, 25, 16), audio=None, generators=generators([0, 1]), steps=3, eta=0.0,
        guidance_scale=2.0, clip=None,
    )  # fmt: skip
    assert not x.is_inference() and not x.requires_grad
    assert x.shape == (2, 25, 16) and torch.isfinite(x).all()


def test_sampler_checks_generators_and_audio_batch(diffusion) -> None:
    with pytest.raises(ShapeError, match="one torch.Generator per candidate"):
        diffusion.sample(analytic_model, (3, 25, 8), audio=None, generators=generators([0]),
                              steps=2, eta=0.0, guidance_scale=1.0, clip=None)  # fmt: skip
    with pytest.raises(ShapeError, match="audio batch"):
        diffusion.sample(analytic_model, (3, 25, 8), audio=torch.zeros(2, 4, 8),
                              generators=generators([0, 1, 2]), steps=2, eta=0.0,
                              guidance_scale=2.0, clip=None)  # fmt: skip
    with pytest.raises(ConfigError, match="sampling steps"):
        diffusion.sample(analytic_model, (1, 25, 8), audio=None, generators=generators([0]),
                              steps=101, eta=0.0, guidance_scale=1.0, clip=None)  # fmt: skip


def test_timestep_spacings() -> None:
    assert ddim_timesteps(1000, 4, "leading") == [750, 500, 250, 0]
    assert ddim_timesteps(1000, 4, "trailing") == [999, 749, 499, 249]
    assert ddim_timesteps(10, 10, "leading") == list(range(9, -1, -1))


# ---------------------------------------------------------------- full loops against goldens

GOLDEN_DDIM = (0.683985710144043, 0.0017099642427638173)  # (sum, mean)
GOLDEN_DDPM = (-17.589929580688477, -0.043974824249744415)


def test_full_ddim_loop_with_the_analytic_model_matches_golden() -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=1000, schedule="linear"))
    audio = torch.linspace(-1, 1, 4 * 8).reshape(1, 4, 8)
    x = d.sample(analytic_model, (2, 25, 8), audio=audio, generators=generators([0, 1]),
                      steps=10, eta=0.5, guidance_scale=2.0, clip=None)  # fmt: skip
    assert x.sum().item() == pytest.approx(GOLDEN_DDIM[0], rel=1e-4)
    assert x.mean().item() == pytest.approx(GOLDEN_DDIM[1], rel=1e-4)


def test_full_ddpm_loop_with_the_analytic_model_matches_golden() -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=50, schedule="linear", beta_end=0.2))
    x = ddpm_sample(d, analytic_model, (2, 25, 8), audio=None, generators=generators([3, 4]),
                    guidance_scale=1.0, clip=None)  # fmt: skip
    assert x.sum().item() == pytest.approx(GOLDEN_DDPM[0], rel=1e-4)
    assert x.mean().item() == pytest.approx(GOLDEN_DDPM[1], rel=1e-4)


# ---------------------------------------------------------------- inpainting and clipping


def test_inpaint_keeps_the_known_frames_exactly(unet, diffusion) -> None:
    known = torch.randn(1, 25, 32, generator=torch.Generator().manual_seed(7))
    mask = torch.zeros(1, 1, 32)
    mask[..., :8] = 1.0
    x = diffusion.sample(
        unet, (3, 25, 32), audio=None, generators=generators([0, 1, 2]), steps=5, eta=0.3,
        guidance_scale=1.0, clip=None, inpaint=(known, mask),
    )  # fmt: skip
    assert torch.equal(x[:, :, :8], known[:, :, :8].expand(3, -1, -1))
    assert not torch.allclose(x[:, :, 8:], known[:, :, 8:].expand(3, -1, -1))


def test_clipped_sampling_stays_inside_the_physical_bounds() -> None:
    d = GaussianDiffusion(DiffusionConfig(timesteps=100, prediction="x0"))
    sanity = SanityConfig(max_abs=2.0, phase_tol=0.05)
    clip = PhysicalClip(np.zeros(25), np.ones(25), *sanity_bounds(sanity))
    wild = lambda x, t, audio=None, context=None: 100 * torch.ones_like(x)  # noqa: E731
    x = d.sample(wild, (2, 25, 8), audio=None, generators=generators([0, 1]), steps=4,
                      eta=0.0, guidance_scale=1.0, clip=clip)  # fmt: skip
    assert math.isclose(x.max().item(), 2.0, rel_tol=1e-5)
    assert x[:, MotionDim.PHASE].max().item() == pytest.approx(1.05, rel=1e-5)
