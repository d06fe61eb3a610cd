"""Kinetic and geometric features of the motion latent (evaluation.motion_features)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cc_motiongen.contract import curvature, time_derivative
from cc_motiongen.data.latents import quat_from_axis_angle
from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.evaluation.motion_features import (
    GEOMETRIC_NAMES,
    GEOMETRIC_STD_FLOOR,
    KINETIC_NAMES,
    KINETIC_STD_FLOOR,
    MIN_FRAMES,
    geometric_features,
    kinetic_features,
    phrase_features,
)
from cc_motiongen.types import MotionDim, PhraseData

FPS = 30.0
K = {name: i for i, name in enumerate(KINETIC_NAMES)}
G = {name: i for i, name in enumerate(GEOMETRIC_NAMES)}
Y_AXIS = np.array([0.0, 1.0, 0.0])


def latent(
    position: np.ndarray, yaw: np.ndarray, fps: float, phase: np.ndarray | None = None
) -> np.ndarray:
    """A float64 ``(F, 25)`` latent obeying the contract: derivatives of position, yaw-only body."""
    frames = position.shape[0]
    v = time_derivative(position, fps)
    a = time_derivative(v, fps)
    m = np.zeros((frames, MotionDim.CHANNELS))
    m[:, MotionDim.POSITION], m[:, MotionDim.VELOCITY], m[:, MotionDim.ACCELERATION] = (
        position,
        v,
        a,
    )
    m[:, MotionDim.QUATERNION] = quat_from_axis_angle(np.broadcast_to(Y_AXIS, (frames, 3)), yaw)
    m[:, MotionDim.TENSION] = 0.5 + 0.1 * np.sin(np.arange(frames) / 7.0)
    m[:, MotionDim.MOMENTUM] = 0.5 * np.sum(v * v, axis=1)
    m[:, MotionDim.CURVATURE] = curvature(v, a)
    m[:, MotionDim.STABILITY] = 0.8
    m[:, MotionDim.PHASE] = np.zeros(frames) if phase is None else phase
    return m


def pulsing_walk(seconds: float = 6.25, phase_shift_s: float = 0.0) -> np.ndarray:
    """Along x at speed ``1 + 0.6 sin(4 pi t)``: peaks at t = 0.125 + k / 2, minima at
    0.375 + k / 2 (13 and 12 in 6.25 s); phase wraps on the minima, or ``phase_shift_s`` later."""
    t = np.arange(round(seconds * FPS)) / FPS
    x = t - 0.6 / (4.0 * np.pi) * np.cos(4.0 * np.pi * t)
    position = np.column_stack([x, np.zeros_like(t), np.zeros_like(t)])
    phase = np.mod(2.0 * (t - 0.375 - phase_shift_s), 1.0)
    return latent(position, np.zeros_like(t), FPS, phase)


# ---------------------------------------------------------------- kinetic


def test_columns_match_the_names_and_are_float64() -> None:
    m = np.stack([pulsing_walk(), pulsing_walk(phase_shift_s=0.1)])
    k, g = kinetic_features(m, FPS), geometric_features(m, FPS)
    assert k.shape == (2, len(KINETIC_NAMES)) and g.shape == (2, len(GEOMETRIC_NAMES))
    assert k.dtype == np.float64 and g.dtype == np.float64
    assert KINETIC_STD_FLOOR.shape == (len(KINETIC_NAMES),)
    assert GEOMETRIC_STD_FLOOR.shape == (len(GEOMETRIC_NAMES),)


def test_a_static_pose_has_zero_kinetic_energy_and_is_all_pause() -> None:
    m = np.tile(latent(np.ones((2, 3)), np.full(2, 0.7), FPS)[:1], (40, 1))[None]
    k, g = kinetic_features(m, FPS)[0], geometric_features(m, FPS)[0]
    for name in ("ke_horizontal", "ke_vertical", "ke_angular", "energy_expenditure"):
        assert k[K[name]] == 0.0, name
    assert k[K["tension_std"]] == 0.0 and k[K["stability_mean"]] == pytest.approx(0.8)
    assert g[G["pause_share"]] == 1.0 and g[G["pause_rate"]] == pytest.approx(1.0 / (40 / FPS))
    for name in ("accent_rate", "speed_minimum_rate", "turn_rate", "phase_wrap_rate"):
        assert g[G[name]] == 0.0, name


def test_a_stated_velocity_without_motion_carries_no_kinetic_energy() -> None:
    m = np.tile(latent(np.zeros((2, 3)), np.zeros(2), FPS)[:1], (32, 1))
    m[:, MotionDim.VELOCITY] = 5.0  # an incoherent latent: says it moves, does not
    k = kinetic_features(m[None], FPS)[0]
    assert k[K["ke_horizontal"]] == 0.0 and k[K["ke_vertical"]] == 0.0


def test_doubling_the_speed_along_the_same_path_quadruples_the_kinetic_energies() -> None:
    fps = 120.0

    def along(u: np.ndarray) -> np.ndarray:  # one path, walked at the pace u(t)
        p = np.column_stack([0.5 * np.sin(u), 0.1 * np.sin(3 * u), 0.3 * np.sin(2 * u) + 0.2 * u])
        return latent(p, 0.6 * u + 0.3 * np.sin(u), fps)

    slow = along(np.arange(961) / fps)[None]  # u from 0 to 8 in 8 s
    fast = along(2.0 * np.arange(481) / fps)[None]  # the same u in 4 s
    ratio = kinetic_features(fast, fps)[0] / kinetic_features(slow, fps)[0]
    for name in ("ke_horizontal", "ke_vertical", "ke_angular"):
        assert ratio[K[name]] == pytest.approx(4.0, rel=0.01), name
    assert ratio[K["energy_expenditure"]] == pytest.approx(16.0, rel=0.02)


def test_features_do_not_change_when_the_whole_dance_turns_about_the_vertical() -> None:
    t = np.arange(150) / FPS
    p = np.column_stack([np.sin(t), 0.05 * np.sin(5 * t), np.cos(1.7 * t)])
    yaw = 1.5 * np.sin(0.8 * t)
    c, s = np.cos(0.9), np.sin(0.9)
    turned = np.column_stack([c * p[:, 0] + s * p[:, 2], p[:, 1], -s * p[:, 0] + c * p[:, 2]])
    a, b = latent(p, yaw, FPS)[None], latent(turned, yaw + 0.9, FPS)[None]
    np.testing.assert_allclose(kinetic_features(b, FPS), kinetic_features(a, FPS), rtol=1e-9)
    np.testing.assert_allclose(geometric_features(b, FPS), geometric_features(a, FPS), atol=1e-12)


# ---------------------------------------------------------------- geometric


def test_accents_minima_and_landings_of_a_pulsing_walk() -> None:
    on, off = geometric_features(np.stack([pulsing_walk(), pulsing_walk(phase_shift_s=0.125)]), FPS)
    seconds = pulsing_walk().shape[0] / FPS
    assert on[G["accent_rate"]] == pytest.approx(13 / seconds)
    assert on[G["speed_minimum_rate"]] == pytest.approx(12 / seconds)
    assert on[G["phase_wrap_rate"]] == pytest.approx(12 / seconds)
    assert on[G["pause_share"]] == 0.0  # the slowest is 0.4 of the mean speed
    assert 0.1 < on[G["fast_share"]] < 0.2  # sin > 0.86: 0.17 of the time, in whole frames
    assert on[G["phase_landing"]] == 1.0  # every wrap on a speed minimum
    assert off[G["phase_landing"]] == 0.0  # an eighth of a second from both events


def test_pauses_are_counted_and_timed() -> None:
    t = np.arange(round(6.0 * FPS)) / FPS
    speed = np.maximum(np.sin(np.pi * t), 0.0)  # moves in [0, 1], [2, 3], [4, 5]; rests between
    x = np.cumsum(speed) / FPS
    g = geometric_features(latent(np.column_stack([x, 0 * t, 0 * t]), 0 * t, FPS)[None], FPS)[0]
    assert g[G["pause_rate"]] == pytest.approx(3.0 / 6.0)
    assert 0.5 <= g[G["pause_share"]] <= 0.56


def test_a_quarter_turn_is_one_turn_and_a_sway_is_none() -> None:
    t = np.arange(round(6.0 * FPS)) / FPS
    ramp = np.clip((t - 2.0) / 0.3, 0.0, 1.0)
    quarter = 0.5 * np.pi * ramp * ramp * (3.0 - 2.0 * ramp)  # smoothstep 0 -> 90 degrees
    sway = np.radians(10.0) * np.sin(2.0 * np.pi * t)
    p = np.column_stack([0.3 * t, 0 * t, 0 * t])
    g = geometric_features(np.stack([latent(p, quarter, FPS), latent(p, sway, FPS)]), FPS)
    assert g[0, G["turn_rate"]] == pytest.approx(1.0 / 6.0)
    assert 0.0 < g[0, G["turn_share"]] < 0.2
    assert g[1, G["turn_rate"]] == 0.0 and g[1, G["turn_share"]] == 0.0


def test_a_batch_row_equals_the_phrase_alone() -> None:
    m = np.stack([pulsing_walk(), pulsing_walk(phase_shift_s=0.2), pulsing_walk()])
    m[2, :, MotionDim.POSITION] *= 1.7
    for f in (kinetic_features, geometric_features):
        batch = f(m, FPS)
        for i in range(3):
            np.testing.assert_allclose(batch[i], f(m[i : i + 1], FPS)[0], rtol=1e-12)


def test_phrase_features_takes_phrases_of_any_length_in_order() -> None:
    phrases = [pulsing_walk(2.0), pulsing_walk(3.0), pulsing_walk(2.0, phase_shift_s=0.1)]
    k, g = phrase_features(phrases, FPS)
    for i, m in enumerate(phrases):
        np.testing.assert_array_equal(k[i], kinetic_features(m[None], FPS)[0])
        np.testing.assert_array_equal(g[i], geometric_features(m[None], FPS)[0])
    bad = phrases[1].copy()
    bad[5, MotionDim.TENSION] = np.nan
    with pytest.raises(DataError, match="non-finite") as info:
        phrase_features([phrases[0], bad], FPS)
    assert info.value.key == "motions[1]"
    with pytest.raises(ShapeError):
        phrase_features([phrases[0], phrases[1][:, :24]], FPS)


# ---------------------------------------------------------------- bad input and edges


def test_short_constant_and_single_phrases_are_finite() -> None:
    t = np.arange(MIN_FRAMES) / FPS
    walk = latent(np.column_stack([t, 0 * t, 0 * t]), 0 * t, FPS)  # constant speed
    for m in (walk[None], np.zeros((1, MIN_FRAMES, MotionDim.CHANNELS))):
        assert np.isfinite(kinetic_features(m, FPS)).all()
        assert np.isfinite(geometric_features(m, FPS)).all()
    for dtype in (np.float64, np.float32):  # rounding ripples of a constant speed are no events
        g = geometric_features(walk[None].astype(dtype), FPS)[0]
        assert g[G["accent_rate"]] == 0.0 and g[G["speed_minimum_rate"]] == 0.0
        assert g[G["pause_share"]] == 0.0 and g[G["fast_share"]] == 0.0


def test_bad_shapes_nan_and_fps_are_typed_errors() -> None:
    with pytest.raises(ShapeError, match=r"\(N, F, 25\)") as info:
        kinetic_features(np.zeros((1, MIN_FRAMES - 1, MotionDim.CHANNELS)), FPS)
    assert info.value.key == "motion"
    with pytest.raises(ShapeError):
        geometric_features(np.zeros((MIN_FRAMES, MotionDim.CHANNELS)), FPS)
    m = np.stack([pulsing_walk(), pulsing_walk()])
    m[1, 3, MotionDim.PHASE] = np.nan
    with pytest.raises(DataError, match="non-finite") as nan_info:
        geometric_features(m, FPS)
    assert "1 NaN/inf in phrases [1]" in str(nan_info.value.found)
    with pytest.raises(DataError, match="frame rate"):
        kinetic_features(m[:1], 0.0)


# ---------------------------------------------------------------- ground truth


@pytest.fixture(scope="module")
def builtin_phrases(tmp_path_factory: pytest.TempPathFactory) -> list[PhraseData]:
    """Two short tracks of the built-in corpus, loaded as ground truth."""
    from cc_motiongen.config import load_settings
    from cc_motiongen.data.loader import PhraseLoader
    from cc_motiongen.data.synthetic import synth_corpus

    settings = load_settings()
    root = Path(tmp_path_factory.mktemp("corpus"))
    synth_corpus(
        root, settings.audio, settings.motion, tracks=2, seed=1, duration=16.0, progress=False
    )
    loader = PhraseLoader(str(root), settings.audio, settings.data, settings.motion)
    return [loader.load(i) for i in range(len(loader))]


def test_ground_truth_features_are_finite_and_follow_the_beat(
    builtin_phrases: list[PhraseData],
) -> None:
    motions = [p.motion for p in builtin_phrases if p.motion is not None]
    fps = builtin_phrases[0].motion_fps
    k, g = phrase_features(motions, fps)
    assert len(motions) >= 4 and np.isfinite(k).all() and np.isfinite(g).all()
    assert (k[:, K["ke_horizontal"]] > 0).all() and (k[:, K["ke_angular"]] > 0).all()
    for row, phrase, m in zip(g, builtin_phrases, motions, strict=True):
        assert phrase.tempo is not None
        seconds = m.shape[0] / fps  # phase completes one cycle per beat: wraps at the tempo
        assert row[G["phase_wrap_rate"]] == pytest.approx(phrase.tempo / 60.0, abs=1.5 / seconds)
    assert g[:, G["phase_landing"]].mean() > 0.6  # the dancer dips on the beats
