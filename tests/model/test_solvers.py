"""The solvers of model/solvers.py: DPM-Solver++ 2M against diffusers'
``DPMSolverMultistepScheduler`` (an independent reference) on the same schedule and timesteps,
for the eps/x0/v parameterisations, with classifier-free guidance; the clip hook seen by every
solver on every x0 estimate; inpainting; DDIM through the shared signature; typed errors."""

from __future__ import annotations

import pytest
import torch
from model_fixtures import generators

from cc_motiongen.config import DiffusionConfig, SamplingConfig
from cc_motiongen.errors import ConfigError
from cc_motiongen.model.diffusion import GaussianDiffusion, ddim_timesteps, make_betas
from cc_motiongen.model.solvers import SOLVERS, get_solver

diffusers = pytest.importorskip("diffusers")

SHAPE = (2, 25, 16)
SCHEDULES = {"linear": "linear", "cosine": "squaredcos_cap_v2"}  # ours -> diffusers' name
PREDICTIONS = {"eps": "epsilon", "x0": "sample", "v": "v_prediction"}
TOL = dict(rtol=1e-5, atol=1e-5)


def analytic_model(x: torch.Tensor, t: torch.Tensor, audio=None, context=None) -> torch.Tensor:
    """A smooth stand-in denoiser: a contraction of x, a time term and an audio term."""
    out = 0.9 * x + 0.01 * (t.float() / 1000).view(-1, 1, 1)
    if audio is not None:
        out = out + 0.1 * audio.mean(dim=1, keepdim=True)
    return out


def reference_dpmpp(d: GaussianDiffusion, timesteps: list[int], x: torch.Tensor, audio, scale):
    """diffusers' DPM-Solver++ 2M loop over our timesteps, guidance computed as ours is."""
    sched = diffusers.DPMSolverMultistepScheduler(
        num_train_timesteps=d.num_timesteps, beta_schedule=SCHEDULES[d.config.schedule],
        prediction_type=PREDICTIONS[d.prediction], algorithm_type="dpmsolver++", solver_order=2,
    )  # fmt: skip
    betas = make_betas(d.config)  # our float64 schedule (diffusers keeps float32 tables)
    sched.betas, sched.alphas = betas, 1 - betas
    sched.alphas_cumprod = torch.cumprod(1 - betas, dim=0)
    sched.set_timesteps(timesteps=timesteps)
    assert sched.timesteps.tolist() == timesteps
    for t in sched.timesteps:
        steps = t.repeat(x.shape[0])
        out = analytic_model(x, steps, audio)
        if audio is not None and scale != 1.0:
            out = torch.lerp(analytic_model(x, steps, torch.zeros_like(audio)), out, scale)
        x = sched.step(out, t, x).prev_sample
    return x


def x_start(seeds: tuple[int, ...]) -> torch.Tensor:
    return torch.cat([torch.randn((1, *SHAPE[1:]), generator=g) for g in generators(seeds)])


# (schedule, spacing, steps, prediction). Not eps on the cosine schedule from t = 999: there
# x0 = (x - sqrt(1 - a) eps) / sqrt(a) with 1 / sqrt(a) = 2e4, and the float32 rounding of either
# side's tables alone moves the result by 6e-5.
CASES = [
    *[("cosine", "leading", 10, p) for p in PREDICTIONS],
    *[("linear", "trailing", 8, p) for p in PREDICTIONS],
    *[("cosine", "trailing", 20, p) for p in ("x0", "v")],
    ("linear", "leading", 25, "eps"),
]


@pytest.mark.parametrize(("schedule", "spacing", "steps", "prediction"), CASES)
def test_dpmpp_2m_solver_matches_diffusers_loop(schedule, spacing, steps, prediction) -> None:
    d = GaussianDiffusion(
        DiffusionConfig(schedule=schedule, prediction=prediction, timestep_spacing=spacing)
    )
    audio = torch.randn(1, 3, SHAPE[2], generator=torch.Generator().manual_seed(5))
    got = d.sample(analytic_model, SHAPE, audio=audio, generators=generators([0, 1]),
                   steps=steps, eta=0.0, guidance_scale=2.5, clip=None,
                   solver="dpmpp_2m")  # fmt: skip
    timesteps = ddim_timesteps(1000, steps, spacing)
    expected = reference_dpmpp(d, timesteps, x_start((0, 1)), audio.expand(2, -1, -1), 2.5)
    torch.testing.assert_close(got, expected, **TOL)


def test_dpmpp_2m_solver_differs_from_ddim_and_agrees_where_both_are_first_order() -> None:
    """Two steps are first order only (first and last): DPM-Solver++ 1 is DDIM with eta 0."""
    d = GaussianDiffusion(DiffusionConfig(prediction="eps"))
    kw = dict(audio=None, eta=0.0, guidance_scale=1.0, clip=None)

    def run(solver: str, steps: int) -> torch.Tensor:
        return d.sample(analytic_model, SHAPE, generators=generators([3, 4]), steps=steps,
                        solver=solver, **kw)  # fmt: skip

    torch.testing.assert_close(run("dpmpp_2m", 2), run("ddim", 2), rtol=1e-5, atol=1e-6)
    assert (run("dpmpp_2m", 10) - run("ddim", 10)).abs().max() > 1e-3


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_every_solver_clips_every_x0_estimate(solver: str) -> None:
    """The clip hook (the x0 clamp and the contract projection in the sampler) sees one x0
    estimate per step, and the sample is the last clipped estimate."""
    d = GaussianDiffusion(DiffusionConfig(prediction="x0"))
    seen: list[torch.Tensor] = []

    def clip(x0: torch.Tensor) -> torch.Tensor:
        seen.append(x0.clone())
        return x0.clamp(-0.5, 0.5)

    wild = lambda x, t, audio=None, context=None: 3 * x + 1  # noqa: E731
    x = d.sample(wild, SHAPE, audio=None, generators=generators([0, 1]), steps=6, eta=0.0,
                 guidance_scale=1.0, clip=clip, solver=solver)  # fmt: skip
    assert len(seen) == 6
    assert torch.equal(x, seen[-1].clamp(-0.5, 0.5))
    assert x.abs().max().item() == pytest.approx(0.5) and seen[-1].abs().max() > 0.5


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_solver_inpainting_keeps_the_known_frames_exactly(solver: str) -> None:
    d = GaussianDiffusion(DiffusionConfig(prediction="v"))
    known = torch.randn(1, 25, 16, generator=torch.Generator().manual_seed(7))
    mask = torch.zeros(1, 1, 16)
    mask[..., :4] = 1.0
    x = d.sample(analytic_model, SHAPE, audio=None, generators=generators([0, 1]), steps=5,
                 eta=0.0, guidance_scale=1.0, clip=None, inpaint=(known, mask),
                 solver=solver)  # fmt: skip
    assert torch.equal(x[:, :, :4], known[:, :, :4].expand(2, -1, -1))
    assert not torch.allclose(x[:, :, 4:], known[:, :, 4:].expand(2, -1, -1))


def test_the_default_solver_is_ddim() -> None:
    d = GaussianDiffusion(DiffusionConfig(prediction="eps"))
    kw = dict(audio=None, steps=7, eta=0.4, guidance_scale=1.0, clip=None)
    a = d.sample(analytic_model, SHAPE, generators=generators([1, 2]), **kw)
    b = d.sample(analytic_model, SHAPE, generators=generators([1, 2]), solver="ddim", **kw)
    assert torch.equal(a, b)


def test_solver_errors_are_typed() -> None:
    d = GaussianDiffusion(DiffusionConfig())
    with pytest.raises(ConfigError, match="unknown solver") as info:
        get_solver("euler")
    assert info.value.key == "sampling.solver"
    with pytest.raises(ConfigError, match="deterministic") as info:
        d.sample(analytic_model, SHAPE, audio=None, generators=generators([0, 1]), steps=4,
                 eta=0.5, guidance_scale=1.0, clip=None, solver="dpmpp_2m")  # fmt: skip
    assert info.value.key == "sampling.eta"
    with pytest.raises(ValueError, match="solver"):
        SamplingConfig(solver="euler")
    assert SamplingConfig().solver in SOLVERS
