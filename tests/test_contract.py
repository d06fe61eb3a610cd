"""The latent contract's formulas (cc_motiongen/contract.py): each one once, the same numbers for
NumPy and torch, time-major ``(..., T, C)`` and channel-first ``(..., C, T)``, against
independent references written frame by frame."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cc_motiongen.contract import (
    RANGES,
    angular_velocity,
    curvature,
    into_range,
    jerk_magnitude,
    phase_rate,
    phase_steps,
    range_excess,
    sign_continuous,
    time_derivative,
    unit_quaternions,
    unwrap_phase,
    wrap_phase,
)
from cc_motiongen.data.latents import quat_conjugate, quat_from_rotvec, quat_multiply
from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim

FPS = 30.0


def both_layouts(f, *arrays: np.ndarray, **kw) -> list[np.ndarray]:
    """``f`` of time-major NumPy arrays, and of the same as channel-first torch tensors (moved
    back where the result has components): the two results must agree."""
    numpy_out = f(*arrays, axis=-2, **kw)
    tensors = [torch.from_numpy(np.ascontiguousarray(np.swapaxes(a, -1, -2))) for a in arrays]
    torch_out = f(*tensors, axis=-1, **kw).numpy()
    if torch_out.ndim == arrays[0].ndim:
        torch_out = np.swapaxes(torch_out, -1, -2)
    return [numpy_out, torch_out]


def random_rotations(frames: int, seed: int) -> np.ndarray:
    """``(frames, 4)`` unit quaternions of a smooth turn, every other frame's sign flipped."""
    rng = np.random.default_rng(seed)
    rotvec = np.cumsum(rng.normal(0, 0.05, (frames, 3)), axis=0)
    q = quat_from_rotvec(rotvec)
    return q * np.where(np.arange(frames) % 2, -1.0, 1.0)[:, None]


def test_jerk_is_the_third_difference_of_position() -> None:
    rng = np.random.default_rng(0)
    p = rng.normal(size=(2, 12, 3))
    reference = np.linalg.norm(np.diff(p, 3, axis=1), axis=-1) * FPS**3
    for got in both_layouts(jerk_magnitude, p, fps=FPS):
        np.testing.assert_allclose(got, reference, rtol=1e-12)
    jitter = np.zeros((10, 3))
    jitter[:, 1] = 1e-3 * (-1.0) ** np.arange(10)  # 1 mm at the Nyquist rate
    np.testing.assert_allclose(jerk_magnitude(jitter, FPS), 8e-3 * FPS**3)  # 216 everywhere


def test_sign_continuity_flips_to_non_negative_dots_and_keeps_the_rotation() -> None:
    q = random_rotations(40, 1)
    for got in both_layouts(sign_continuous, q):
        assert (np.sum(got[1:] * got[:-1], axis=-1) >= 0).all()
        np.testing.assert_array_equal(np.abs(got), np.abs(q))  # only signs change
        np.testing.assert_array_equal(got[0], q[0])
    unit = both_layouts(unit_quaternions, 3.0 * q)
    np.testing.assert_allclose(unit[0], unit[1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(unit[0], axis=-1), 1.0, rtol=1e-12)


def test_angular_velocity_is_twice_the_vector_part_of_dq_conj_q() -> None:
    q = sign_continuous(random_rotations(30, 2))
    dq = time_derivative(q, FPS)
    reference = 2.0 * quat_multiply(dq, quat_conjugate(q))[:, 1:]  # the Hamilton product
    for got in both_layouts(angular_velocity, q, fps=FPS):
        np.testing.assert_allclose(got, reference, rtol=1e-10, atol=1e-12)
    spin = quat_from_rotvec(np.outer(np.arange(30) / FPS, [0.0, 2.0, 0.0]))  # 2 rad/s about y
    np.testing.assert_allclose(angular_velocity(spin, FPS)[1:-1], [[0, 2.0, 0]] * 28, atol=2e-3)


def test_curvature_is_the_normal_acceleration_over_the_floored_speed() -> None:
    rng = np.random.default_rng(3)
    v, a = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    reference = np.stack(
        [(a[t] - (a[t] @ v[t]) / (v[t] @ v[t]) * v[t]) / (v[t] @ v[t] + 1.0) for t in range(20)]
    )
    for got in both_layouts(curvature, v, a):
        np.testing.assert_allclose(got, reference, rtol=1e-12)
    circle_v = np.array([[2.0, 0.0, 0.0]])
    circle_a = np.array([[0.0, 0.0, 4.0 / 0.5]])  # |v|^2 / r on a 0.5 m circle
    np.testing.assert_allclose(curvature(circle_v, circle_a), [[0, 0, 2.0 * 4 / 5]])  # 1/r damped


def test_phase_unwraps_at_drops_of_wrap_min_and_has_the_beat_rate() -> None:
    t = np.arange(90) / FPS
    beat_rate = 2.0  # cycles per second: 120 bpm
    phase = wrap_phase(0.3 + beat_rate * t)
    assert ((phase >= 0) & (phase < 1)).all()
    np.testing.assert_allclose(unwrap_phase(phase, 0.5), 0.3 + beat_rate * t, atol=1e-12)
    assert phase_rate(phase[None], FPS, 0.5)[0] == pytest.approx(beat_rate, rel=1e-12)
    steps = phase_steps(torch.from_numpy(phase), 0.5).numpy()
    np.testing.assert_allclose(steps, beat_rate / FPS, atol=1e-12)  # wraps read as steps
    small_drop = np.array([0.5, 0.4, 0.45])  # 0.1 backward is no wrap
    np.testing.assert_allclose(unwrap_phase(small_drop, 0.5), small_drop)
    assert float(wrap_phase(np.array([-1e-20]))[0]) == 0.0  # mod rounds to 1.0: a wrap
    assert float(wrap_phase(torch.tensor([-1e-20], dtype=torch.float64))[0]) == 0.0


def test_ranges_clamp_and_measure_the_bounded_channels() -> None:
    assert set(RANGES) == {MotionDim.TENSION, MotionDim.MOMENTUM, MotionDim.STABILITY}
    values = np.array([[-0.2, 0.5, 1.3]])
    np.testing.assert_allclose(into_range(values, MotionDim.TENSION), [[0.0, 0.5, 1.0]])
    momentum = into_range(torch.from_numpy(values), MotionDim.MOMENTUM)
    np.testing.assert_allclose(momentum.numpy(), [[0.0, 0.5, 1.3]])
    np.testing.assert_allclose(range_excess(values, *RANGES[MotionDim.STABILITY]), [0.3])
    np.testing.assert_allclose(range_excess(values, *RANGES[MotionDim.MOMENTUM]), [0.2])


def test_the_time_axis_is_named_by_the_layout() -> None:
    with pytest.raises(ShapeError, match="time axis"):
        sign_continuous(np.zeros((4, 4)), axis=0)


def test_time_derivative_is_the_latent_contract() -> None:
    fps = 30.0
    t = np.arange(6)[:, None] / fps
    x = np.concatenate([3.0 * t, t**2], axis=1)
    d = time_derivative(x, fps)
    np.testing.assert_allclose(d[:, 0], 3.0)
    inside = 2 * t[1:-1, 0]  # central difference of t^2 is exact
    np.testing.assert_allclose(d[1:-1, 1], inside)
    np.testing.assert_allclose(d[0, 1], (x[1, 1] - x[0, 1]) * fps)
    np.testing.assert_allclose(d[-1, 1], (x[-1, 1] - x[-2, 1]) * fps)


def _contract(x: np.ndarray, fps: float) -> np.ndarray:
    """The README's formula frame by frame, in float64: an independent reference of (T, C)."""
    frames = x.shape[0]
    out = np.zeros(x.shape, dtype=np.float64)
    for t in range(frames):
        if t == 0:
            out[t] = (x[1] - x[0]) * fps
        elif t == frames - 1:
            out[t] = (x[t] - x[t - 1]) * fps
        else:
            out[t] = (x[t + 1] - x[t - 1]) * fps / 2
    return out


DERIVATIVE_TOL = 1e-6  # the agreement asked of every derivative caller


@pytest.mark.parametrize("frames", [2, 3, 17])
def test_one_derivative_serves_numpy_torch_and_the_model_layout(frames: int) -> None:
    rng = np.random.default_rng(frames)
    x = rng.normal(size=(3, frames, 4))  # (B, F, C) time-major
    rates = np.array([30.0, 24.0, 60.0])
    ref = np.stack([_contract(x[b], rates[b]) for b in range(3)])
    np.testing.assert_allclose(time_derivative(x[0], 30.0), ref[0], rtol=0, atol=DERIVATIVE_TOL)
    batched = time_derivative(x, rates[:, None, None])  # numpy, time axis -2
    np.testing.assert_allclose(batched, ref, rtol=0, atol=DERIVATIVE_TOL)
    single = time_derivative(torch.from_numpy(x[1]), 24.0)  # refine's (F, C) torch
    np.testing.assert_allclose(single.numpy(), ref[1], rtol=0, atol=DERIVATIVE_TOL)
    bct = torch.from_numpy(x).transpose(1, 2)  # the losses' (B, C, T), one rate per sample
    got = time_derivative(bct, torch.from_numpy(rates).reshape(-1, 1, 1), axis=-1)
    np.testing.assert_allclose(got.transpose(1, 2).numpy(), ref, rtol=0, atol=DERIVATIVE_TOL)


def test_derivative_keeps_float32_and_autograd() -> None:
    x = np.random.default_rng(3).normal(size=(9, 2)).astype(np.float32)
    d = time_derivative(x, np.float64(30.0))  # a NumPy float64 rate does not promote
    assert d.dtype == np.float32
    np.testing.assert_allclose(d, _contract(x.astype(np.float64), 30.0), rtol=1e-6, atol=1e-4)
    xt = torch.from_numpy(x.astype(np.float64)).requires_grad_(True)
    time_derivative(xt, 30.0).sum().backward()
    expected = _contract(np.eye(9), 30.0).T @ np.ones(9)  # d sum(D x) / dx = D^T 1, per channel
    assert xt.grad is not None
    np.testing.assert_allclose(xt.grad.numpy(), np.stack([expected] * 2, axis=1), atol=1e-9)


@pytest.mark.parametrize("x", [np.zeros((1, 3)), torch.zeros(2, 3, 1)])
def test_derivative_of_one_frame_is_refused(x: np.ndarray | torch.Tensor) -> None:
    with pytest.raises(ShapeError, match="at least 2 frames"):
        time_derivative(x, 30.0, axis=-2 if isinstance(x, np.ndarray) else -1)
