"""The in-loop contract projection (model/projection.py): coherent, idempotent, batched.

Random x0 estimates (what a denoiser emits early in sampling: noise in every channel) are
projected and then checked by the real sanity checker: the checks the projection satisfies by
construction must pass with values at float rounding, far below their thresholds.
"""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import Tensor

import cc_motiongen
import cc_motiongen.model.projection as contract
from cc_motiongen.config import SanityConfig
from cc_motiongen.contract import angular_velocity, derivative_operator, time_derivative
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import ShapeError
from cc_motiongen.model.projection import ContractProjection, chain, steps_at_rate
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.sanity import SanityChecker

FPS = 30.0
TEMPO = 112.0
FRAMES = 128
BY_CONSTRUCTION = (  # the checks a projected motion meets exactly (up to float rounding)
    "finite",
    "quaternion_norm",
    "phase_range",
    "phase_monotonic",
    "velocity_coherence",
    "acceleration_coherence",
    "tension_range",
    "momentum_range",
    "stability_range",
    "curvature_range",
)
ROUNDING = 1e-4  # float32 rounding of the exact checks (the thresholds are 0.01 and up)


@pytest.fixture(scope="module")
def normalizer() -> Normalizer:
    path = Path(cc_motiongen.__file__).parent / "assets" / "model" / "normalizer.json"
    return Normalizer.load(path)


@pytest.fixture(scope="module")
def projection(normalizer: Normalizer) -> ContractProjection:
    return ContractProjection(SanityConfig(), normalizer.motion_mean, normalizer.motion_std)


def random_estimates(normalizer: Normalizer, n: int, seed: int, frames: int = FRAMES):
    """``(n, 25, frames)`` physical motion of normalised white noise (an early x0 estimate)."""
    g = torch.Generator().manual_seed(seed)
    noise = torch.randn(n, MotionDim.CHANNELS, frames, generator=g)
    return normalizer.denormalize_motion(noise)


def measured(x: torch.Tensor, tempo: float | None = TEMPO) -> dict[str, np.ndarray]:
    motion = x.double().numpy().transpose(0, 2, 1).astype(np.float32)
    return SanityChecker(SanityConfig()).measure(motion, FPS, tempo)


def test_projected_random_estimates_meet_the_contract_checks(projection, normalizer) -> None:
    x = random_estimates(normalizer, 6, seed=0)
    before = measured(x)
    assert (before["velocity_coherence"] > 1).all() and (before["phase_monotonic"] > 0.1).all()
    values = measured(projection.physical(x, FPS, TEMPO))
    for name in BY_CONSTRUCTION:
        bound = SanityConfig().curvature_max if name == "curvature_range" else ROUNDING
        assert (values[name] <= bound).all(), (name, values[name])
    # the phase rate is pulled to half the tolerance; where a step sits at the step cap (a
    # half-beat jump of the noise) the added ramp is cut there, so some fall short of it
    half = 0.5 * SanityConfig().phase_rate_tol
    assert np.median(values["phase_rate"]) <= half + 1e-4
    assert (values["phase_rate"] <= SanityConfig().phase_rate_tol).all()


def test_projection_without_tempo_leaves_the_rate_alone(projection, normalizer) -> None:
    x = random_estimates(normalizer, 3, seed=1)
    values = measured(projection.physical(x, FPS, None), tempo=None)
    assert (values["phase_monotonic"] <= ROUNDING).all()
    with_tempo = projection.physical(x, FPS, TEMPO)
    assert torch.equal(
        projection.physical(x, FPS, None)[:, : MotionDim.PHASE], with_tempo[:, : MotionDim.PHASE]
    )


def test_projection_is_idempotent(projection, normalizer) -> None:
    x = random_estimates(normalizer, 4, seed=2).double()
    once = projection.physical(x, FPS, TEMPO)
    twice = projection.physical(once, FPS, TEMPO)
    scale = once.abs().amax(dim=(0, 2), keepdim=True).clamp_min(1.0)
    assert torch.allclose(twice / scale, once / scale, atol=1e-9, rtol=0)


def test_a_long_motion_takes_the_sparse_solve_with_the_same_projection(
    projection, normalizer, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A stitched song (over DENSE_MAX_FRAMES frames) is solved sparsely: the same projection
    as the dense map's, and it meets the contract checks by construction."""
    frames = contract.DENSE_MAX_FRAMES + 88
    x = random_estimates(normalizer, 2, seed=5, frames=frames).double()
    sparse_out = projection.physical(x, FPS, TEMPO)
    monkeypatch.setattr(contract, "DENSE_MAX_FRAMES", 10**6)
    dense_out = projection.physical(x, FPS, TEMPO)
    scale = dense_out.abs().amax(dim=(0, 2), keepdim=True).clamp_min(1.0)
    assert torch.allclose(sparse_out / scale, dense_out / scale, atol=1e-9, rtol=0)
    values = measured(sparse_out)
    assert (values["velocity_coherence"] <= ROUNDING).all()
    assert (values["acceleration_coherence"] <= ROUNDING).all()


@pytest.mark.parametrize("frames", [2, 3, 4, 17, 256])
def test_the_banded_derivative_is_the_contract_derivative_exactly(frames: int) -> None:
    """Entry for entry (so every projection is bit for bit what it was) the derivative of the
    identity, and ``D @ x`` is ``time_derivative(x)`` (up to the rounding of a product)."""
    d = derivative_operator(frames, 29.97)
    dense = time_derivative(np.eye(frames), 29.97, axis=0)
    assert np.array_equal(d.toarray(), dense)
    x = np.random.default_rng(0).standard_normal((frames, 3))
    assert np.allclose(d @ x, time_derivative(x, 29.97, axis=0), rtol=1e-12, atol=1e-12)


SONG_FRAMES = 9 * 60 * 30  # a nine-minute song at 30 fps


def test_a_song_length_projection_takes_memory_linear_in_its_frames(projection) -> None:
    """The operators and the coherent solve of a nine-minute song: a few MB of NumPy memory
    (its dense F x F float64 matrix alone would be 2.1 GB), two nonzeros per derivative row."""
    rng = np.random.default_rng(1)
    stated = [rng.standard_normal((SONG_FRAMES, 3)) for _ in range(3)]
    tracemalloc.start()
    try:
        solve = contract.CoherentPath(SONG_FRAMES, FPS, projection.path_scales["position"])
        p, v, a = solve(*stated)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    d = solve.ops[1]
    assert d.nnz == 2 * SONG_FRAMES and d.shape == (SONG_FRAMES, SONG_FRAMES)
    assert peak < 64 * 2**20, f"{peak / 2**20:.0f} MB"  # dense: 8 * F^2 = 2100 MB
    assert np.allclose(v, time_derivative(p, FPS, axis=0)) and np.isfinite(a).all()
    with pytest.raises(ShapeError, match="at least 2 frames"):
        derivative_operator(1, FPS)


def test_projection_is_batched_over_candidates(projection, normalizer) -> None:
    """Equal up to float rounding (a matrix product of 5 rows and of 1 may round apart)."""
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-3)):
        x = random_estimates(normalizer, 5, seed=3).to(dtype)
        batch = projection.physical(x, FPS, TEMPO)
        single = torch.cat([projection.physical(x[k : k + 1], FPS, TEMPO) for k in range(5)])
        scale = batch.abs().amax(dim=(0, 2), keepdim=True).clamp_min(1.0)
        assert torch.allclose(batch / scale, single / scale, atol=tol, rtol=0), dtype


def test_normalised_hook_is_the_physical_projection_in_normalised_units(
    projection, normalizer
) -> None:
    g = torch.Generator().manual_seed(4)
    x0 = torch.randn(3, MotionDim.CHANNELS, FRAMES, generator=g)
    hook = projection.normalised(FRAMES, FPS, TEMPO)
    expected = normalizer.normalize_motion(
        projection.physical(normalizer.denormalize_motion(x0), FPS, TEMPO)
    )
    assert torch.allclose(hook(x0), expected, atol=1e-5)
    with pytest.raises(ShapeError):
        hook(x0[..., :-1])


def test_rate_correction_keeps_phase_monotone_and_lands_on_the_band() -> None:
    t = torch.arange(64, dtype=torch.float64)
    fast = torch.cat([torch.zeros(1), torch.full((63,), 0.2, dtype=torch.float64)])
    slow = torch.cat([torch.zeros(1), torch.full((63,), 0.01, dtype=torch.float64)])
    steps = torch.stack([fast, slow])
    out = steps_at_rate(steps, 0.05, 0.06, cap=0.49)
    u = torch.cumsum(out, -1)
    tc = t - t.mean()
    slope = ((u - u.mean(-1, keepdim=True)) * tc).sum(-1) / (tc * tc).sum()
    assert torch.allclose(slope, torch.tensor([0.06, 0.05], dtype=torch.float64))
    assert (out >= 0).all() and out[:, 0].eq(0).all()


def test_chain_applies_hooks_in_order() -> None:
    assert chain(None, None) is None
    double, plus = (lambda x: 2 * x), (lambda x: x + 1)
    assert chain(None, double) is double
    assert float(chain(double, plus)(torch.ones(1))) == 3.0


def test_given_beats_the_phase_is_the_music_beat_phase(projection, normalizer) -> None:
    """Beats every 0.5357 s (112 bpm) from 0.2 s: the projected phase wraps on the frame at or
    just after each beat and equals the beat phase between; a row without beats keeps its own
    (monotone) phase; the result still passes the checker's phase checks at the tempo."""
    x = random_estimates(normalizer, 2, seed=5)
    period = 60.0 / TEMPO
    beats = 0.2 + period * np.arange(8)
    out = projection.physical(x, FPS, TEMPO, beats=(beats, np.zeros(0)))
    times = np.arange(FRAMES) / FPS
    expected = np.mod((times - 0.2) / period, 1.0)
    np.testing.assert_allclose(out[0, MotionDim.PHASE].numpy(), expected, atol=1e-5)
    wraps = np.flatnonzero(np.diff(out[0, MotionDim.PHASE].numpy()) < -0.5) + 1
    np.testing.assert_array_equal(wraps, np.ceil(beats[beats < times[-1]] * FPS - 1e-9))
    alone = projection.physical(x[1:], FPS, TEMPO)
    torch.testing.assert_close(out[1, MotionDim.PHASE], alone[0, MotionDim.PHASE])
    values = measured(out)
    assert (values["phase_rate"] <= SanityConfig().phase_rate_tol).all()
    assert (values["phase_monotonic"] <= ROUNDING).all()


def test_beats_are_given_once_or_per_row(projection, normalizer) -> None:
    x = random_estimates(normalizer, 3, seed=6)
    with pytest.raises(ShapeError, match="once per row"):
        projection.physical(x, FPS, TEMPO, beats=(np.arange(4.0), np.arange(4.0)))


def test_a_noisy_quaternion_follows_its_stated_angular_velocity(projection, normalizer) -> None:
    """A turn at 1 rad/s about y, its quaternion jittered by white noise of 0.02 and its
    angular velocity exact: the projected orientation is the coherent path nearest to both,
    so the jitter mostly goes (the rotation error falls at least threefold, the angular velocity
    is the turn's), while the noise-free turn is kept to rounding."""
    t = torch.arange(FRAMES, dtype=torch.float64) / FPS
    turn = torch.stack([torch.cos(t / 2), 0 * t, torch.sin(t / 2), 0 * t])  # (4, F)
    x = random_estimates(normalizer, 1, seed=7).double()
    x[0, MotionDim.QUATERNION] = turn
    x[0, MotionDim.ANGULAR_VELOCITY] = angular_velocity(turn, FPS, axis=-1)  # the contract's
    kept = projection.physical(x, FPS)[0, MotionDim.QUATERNION]
    torch.testing.assert_close(kept, turn, atol=1e-9, rtol=0)
    g = torch.Generator().manual_seed(8)
    noisy = x.clone()
    noisy[0, MotionDim.QUATERNION] += 0.02 * torch.randn(4, FRAMES, generator=g, dtype=x.dtype)

    def angle(q: Tensor) -> Tensor:  # (4, F) rotation from the true turn, radians
        q = q / torch.linalg.vector_norm(q, dim=0, keepdim=True)
        return 2 * torch.arccos(torch.sum(q * turn, dim=0).abs().clamp(max=1.0))

    out = projection.physical(noisy, FPS)
    before = angle(noisy[0, MotionDim.QUATERNION]).square().mean().sqrt()
    after = angle(out[0, MotionDim.QUATERNION]).square().mean().sqrt()
    assert after < before / 3, (float(before), float(after))
    rate = out[0, MotionDim.ANGULAR_VELOCITY][:, 4:-4]
    assert torch.allclose(rate[1], torch.ones_like(rate[1]), atol=0.2)
