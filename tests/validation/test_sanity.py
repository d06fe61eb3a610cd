"""Sanity checks: every corruption of a valid phrase fails the check meant to catch it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cc_motiongen.config import SanityConfig, load_settings
from cc_motiongen.contract import time_derivative
from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import MotionDim, MotionTrajectory
from cc_motiongen.validation.sanity import CHECK_NAMES, SanityChecker
from real_data import SHARED_DATA
from selection_latents import Song

FPS = 30.0
TEMPO = 120.0


@pytest.fixture
def checker() -> SanityChecker:
    return SanityChecker(SanityConfig())


@pytest.fixture
def motion(make_motion) -> np.ndarray:
    return make_motion()


def check(checker: SanityChecker, m: np.ndarray, fps: float = FPS, tempo=TEMPO):
    return checker.check(MotionTrajectory(m, fps), tempo)


def with_position(m: np.ndarray, position: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Replace position and keep velocity and acceleration coherent with it."""
    out = m.copy()
    out[:, MotionDim.POSITION] = position
    out[:, MotionDim.VELOCITY] = time_derivative(position, fps)
    out[:, MotionDim.ACCELERATION] = time_derivative(out[:, MotionDim.VELOCITY], fps)
    return out


def z_rotation(deg: float) -> np.ndarray:
    half = np.radians(deg) / 2
    return np.array([np.cos(half), 0.0, 0.0, np.sin(half)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w = a[..., 0] * b[0] - a[..., 1:] @ b[1:]
    v = a[..., :1] * b[1:] + b[0] * a[..., 1:] + np.cross(a[..., 1:], b[1:])
    return np.concatenate([w[..., None], v], axis=-1)


def test_valid_phrase_passes_every_check(checker, motion):
    report = check(checker, motion)
    assert report.passed, report.summary()
    assert tuple(c.name for c in report.checks) == CHECK_NAMES
    assert all(c.passed is True for c in report.checks)


def test_nan_fails_finite_and_skips_the_rest(checker, motion):
    motion[17, 5] = np.nan
    report = check(checker, motion)
    assert report.failed == ("finite",)
    assert report.checks[0].value == 1.0
    assert all(c.passed is None and c.value is None for c in report.checks[1:])


def test_inf_fails_finite(checker, motion):
    motion[3, MotionDim.PHASE] = np.inf
    assert check(checker, motion).failed == ("finite",)


def test_single_frame_position_spike_fails_jerk_max(checker, motion):
    motion[120, 0] += 0.5
    report = check(checker, motion)
    assert "jerk_max" in report.failed
    assert "jerk_max" in report.summary()


def test_single_frame_spike_in_any_channel_fails_max_abs(checker, motion):
    motion[60, MotionDim.TENSION] = 10 * checker.config.max_abs
    report = check(checker, motion)
    assert "max_abs" in report.failed
    value = next(c for c in report.checks if c.name == "max_abs").value
    assert value == pytest.approx(10 * checker.config.max_abs)


def test_jerk_burst_fails_percentile_but_not_max(checker, motion):
    """Frequent jerk between the two thresholds is what the percentile check is for."""
    c = checker.config
    target = 0.5 * (c.jerk_percentile + c.jerk_max)  # inside the band the percentile guards
    frames = np.arange(90, 150)
    # A quarter of the frame rate under a Hann window (an abrupt start would be a spike)
    burst = np.sin(2 * np.pi * (FPS / 4) * frames / FPS) * np.hanning(frames.size)
    unit_jerk = np.abs(np.diff(burst, n=3)).max() * FPS**3
    pos = motion[:, MotionDim.POSITION].copy()
    pos[frames, 1] += target / unit_jerk * burst
    report = check(checker, with_position(motion, pos))
    assert "jerk_percentile" in report.failed
    assert "jerk_max" not in report.failed


def test_denormalised_quaternion_fails_norm_only(checker, motion):
    motion[50:60, MotionDim.QUATERNION] *= 1.2
    report = check(checker, motion)
    assert report.failed == ("quaternion_norm",)
    value = next(c for c in report.checks if c.name == "quaternion_norm").value
    assert value == pytest.approx(0.2, rel=1e-6)


def test_ninety_degree_rotation_jump_fails_continuity(checker, motion):
    q = motion[:, MotionDim.QUATERNION]
    motion[120:, MotionDim.QUATERNION] = quat_mul(q[120:], z_rotation(90.0))
    report = check(checker, motion)
    assert report.failed == ("quaternion_continuity",)
    value = next(c for c in report.checks if c.name == "quaternion_continuity").value
    assert value == pytest.approx(90.0, abs=5.0)


def test_quaternion_sign_flip_passes(checker, motion):
    motion[100:, MotionDim.QUATERNION] *= -1.0
    motion[7, MotionDim.QUATERNION] *= -1.0
    report = check(checker, motion)
    assert report.passed, report.summary()


def test_phase_stepping_back_fails_monotonic(checker, motion):
    motion[100:, MotionDim.PHASE] = np.mod(motion[100:, MotionDim.PHASE] - 0.2, 1.0)
    report = check(checker, motion)
    assert "phase_monotonic" in report.failed


def test_phase_wrap_from_099_to_001_passes(checker, make_motion):
    fps = 100.0  # 120 bpm at 100 fps advances 0.02 a frame: ... 0.97, 0.99, 0.01, 0.03 ...
    m = make_motion(Song(beat0=-0.005), frames=300, fps=fps)
    phase = m[:, MotionDim.PHASE]
    i = int(np.argmax(np.diff(phase) < 0))
    assert phase[i] == pytest.approx(0.99) and phase[i + 1] == pytest.approx(0.01)
    report = check(checker, m, fps=fps)
    assert report.passed, report.summary()


def test_phase_at_double_tempo_fails_rate(checker, motion):
    t = np.arange(motion.shape[0]) / FPS
    motion[:, MotionDim.PHASE] = np.mod(t * 2 * TEMPO / 60, 1.0)
    report = check(checker, motion)
    assert report.failed == ("phase_rate",)
    value = next(c for c in report.checks if c.name == "phase_rate").value
    assert value == pytest.approx(1.0, abs=0.02)


def test_phase_rate_is_skipped_without_tempo(checker, motion):
    t = np.arange(motion.shape[0]) / FPS
    motion[:, MotionDim.PHASE] = np.mod(t * 2 * TEMPO / 60, 1.0)
    report = check(checker, motion, tempo=None)
    rate = next(c for c in report.checks if c.name == "phase_rate")
    assert report.passed and rate.passed is None and rate.value is None


def test_phase_out_of_range_fails_range(checker, motion):
    motion[:, MotionDim.PHASE] += 0.3
    assert "phase_range" in check(checker, motion).failed


def test_velocity_inconsistent_with_position_fails_coherence(checker, motion):
    motion[:, MotionDim.VELOCITY] = np.roll(motion[:, MotionDim.VELOCITY], 6, axis=0)
    assert "velocity_coherence" in check(checker, motion).failed


def test_scaled_velocity_fails_coherence(checker, motion):
    motion[:, MotionDim.VELOCITY] *= 1.5
    assert "velocity_coherence" in check(checker, motion).failed


def test_acceleration_inconsistent_with_velocity_fails_coherence(checker, motion):
    motion[:, MotionDim.ACCELERATION] *= -1.0
    report = check(checker, motion)
    assert report.failed == ("acceleration_coherence",)


def test_acceleration_check_can_be_disabled(motion):
    motion[:, MotionDim.ACCELERATION] *= -1.0
    checker = SanityChecker(SanityConfig(check_acceleration=False))
    report = check(checker, motion)
    acc = next(c for c in report.checks if c.name == "acceleration_coherence")
    assert report.passed and acc.passed is None


def test_constant_position_offset_passes(checker, motion):
    motion[:, MotionDim.POSITION] += np.array([1.5, -2.0, 0.75])
    report = check(checker, motion)
    assert report.passed, report.summary()


def test_motion_at_the_sampler_clamp_passes_max_abs():
    """The sampler's x0 clamp is the sanity bound, so clamped values pass it."""
    settings = load_settings()
    bound = settings.sanity.max_abs  # the clamp when diffusion.clip_value is unset (model/clamp.py)
    rng = np.random.default_rng(0)
    wild = np.clip(rng.normal(0, 1e3, (2, 64, 25)), -bound, bound)
    reports = SanityChecker(settings.sanity).check_batch(wild, FPS)
    assert all(r.checks[1].name == "max_abs" and r.checks[1].passed for r in reports)
    assert all(r.checks[1].value == pytest.approx(bound) for r in reports)


def test_check_batch_equals_check_one_at_a_time(checker, make_motion):
    rng = np.random.default_rng(3)
    batch = np.stack([make_motion(seed=s) for s in range(6)])
    batch[1, 40, 2] += 0.3
    batch[2, :, MotionDim.QUATERNION] *= 1.1
    batch[3, 10, 10] = np.nan
    batch[4] += rng.normal(0, 0.05, batch[4].shape)
    batch = np.concatenate([batch, rng.normal(0, 1, (4, 240, 25))])
    reports = checker.check_batch(batch, FPS, TEMPO)
    singles = [check(checker, m) for m in batch]
    assert reports == singles
    assert [r.passed for r in reports][:4] == [True, False, False, False]


def test_float32_and_float64_give_the_same_verdicts(checker, make_motion):
    batch = np.stack([make_motion(seed=s) for s in range(3)])
    a = checker.check_batch(batch, FPS, TEMPO)
    b = checker.check_batch(batch.astype(np.float32), FPS, TEMPO)
    assert [r.passed for r in a] == [r.passed for r in b] == [True] * 3


def test_empty_batch_gives_no_reports(checker):
    assert checker.check_batch(np.zeros((0, 32, 25)), FPS) == []


def test_summary_names_failures_with_value_and_threshold(checker, motion):
    motion[50:60, MotionDim.QUATERNION] *= 1.2
    summary = check(checker, motion).summary()
    assert summary.startswith("quaternion_norm: 0.2")
    assert f"{checker.config.quat_norm_tol:.4g}" in summary


@pytest.mark.parametrize(
    "shape", [(2, 10, 24), (10, 25), (1, 3, 25)], ids=["channels", "rank", "frames"]
)
def test_wrong_shape_is_a_shape_error(checker, shape):
    with pytest.raises(ShapeError, match=r"\(N, F, 25\)"):
        checker.check_batch(np.zeros(shape), FPS)


@pytest.mark.parametrize("fps, tempo", [(0.0, None), (np.nan, None), (30.0, -5.0)])
def test_bad_rate_or_tempo_is_a_data_error(checker, fps, tempo):
    with pytest.raises(DataError):
        checker.check_batch(np.zeros((1, 16, 25)), fps, tempo)


# ---------------------------------------------------------------- ground truth passes


def test_builtin_corpus_ground_truth_passes_every_check(checker, builtin_corpus):
    phrases = [p for p in builtin_corpus if p.motion is not None]
    assert len(phrases) >= 25
    failures = [
        (p.track_id, p.phrase_id, report.summary())
        for p in phrases
        for report in checker.check_batch(p.motion[None], p.motion_fps, p.tempo)
        if not report.passed
    ]
    assert failures == []


@pytest.mark.parametrize("fps", [24.0, 30.0, 60.0, 120.0])
def test_encoded_cmu_mocap_passes_every_check(cmu_takes, fps):
    from cc_motiongen.data.mocap import encode_take

    settings = load_settings()
    checker = SanityChecker(settings.sanity)
    phrases = [e for take in cmu_takes for e in encode_take(take, fps=fps, audio=settings.audio)]
    assert len(phrases) >= 5
    failures = [
        (e.span.phrase_id, report.summary())
        for e in phrases
        for report in checker.check_batch(e.motion[None], fps, e.span.tempo)
        if not report.passed
    ]
    assert failures == []


def test_mocap_paired_with_a_real_loop_passes_with_the_songs_tempo(cmu_takes):
    """Phase then follows the tracked music beats; tempo is the song's phrase tempo."""
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.data.mocap import encode_take

    loop = SHARED_DATA / "loops" / "loop_amen_full.flac"
    if not loop.is_file():
        pytest.skip(f"real data file {loop} is absent")
    settings = load_settings()
    song = analyze_audio(loop, settings.audio, progress=False)
    checker = SanityChecker(settings.sanity)
    for take in cmu_takes:
        for e in encode_take(take, fps=30.0, audio=settings.audio, song=song):
            report = checker.check_batch(e.motion[None], 30.0, e.span.tempo)[0]
            assert report.passed, report.summary()


@settings(max_examples=80, deadline=None)
@given(
    motion=arrays(
        np.float64,
        st.tuples(st.integers(1, 3), st.integers(4, 40), st.just(25)),
        elements=st.one_of(
            st.floats(-1e300, 1e300, allow_nan=False), st.sampled_from([np.nan, np.inf, 1.0])
        ),
    ),
    tempo=st.one_of(st.none(), st.floats(20, 300)),
)
def test_any_input_gives_well_formed_reports(motion, tempo):
    checker = SanityChecker(SanityConfig())
    reports = checker.check_batch(motion, 30.0, tempo)
    assert reports == [checker.check(MotionTrajectory(m, 30.0), tempo) for m in motion]
    for m, report in zip(motion, reports, strict=True):
        assert tuple(c.name for c in report.checks) == CHECK_NAMES
        assert report.passed == all(c.passed is not False for c in report.checks)
        assert (report.checks[0].passed is True) == bool(np.isfinite(m).all())
        for c in report.checks:
            assert c.passed is None or (c.value is not None and not np.isnan(c.value))


@pytest.mark.parametrize(
    ("channel", "value", "name", "excess"),
    [
        (MotionDim.TENSION, -0.3, "tension_range", 0.3),
        (MotionDim.TENSION, 1.25, "tension_range", 0.25),
        (MotionDim.MOMENTUM, -0.5, "momentum_range", 0.5),
        (MotionDim.STABILITY, 1.5, "stability_range", 0.5),
        (MotionDim.STABILITY, -0.2, "stability_range", 0.2),
    ],
)
def test_channel_outside_its_physical_range_fails_its_range_check_only(
    checker, motion, channel, value, name, excess
):
    """A negative kinetic energy or an extension ratio above 1 is motion no body can make."""
    motion[40:70, channel] = value
    report = check(checker, motion)
    assert report.failed == (name,)
    measured = next(c for c in report.checks if c.name == name).value
    assert measured == pytest.approx(excess, rel=1e-6)


def test_curvature_beyond_ground_truth_fails_curvature_range(checker, motion):
    bound = checker.config.curvature_max
    motion[80, MotionDim.CURVATURE] = (0.0, 0.8 * bound, 0.8 * bound)  # |c| = 1.13 bound
    report = check(checker, motion)
    assert report.failed == ("curvature_range",)
    measured = next(c for c in report.checks if c.name == "curvature_range").value
    assert measured == pytest.approx(np.hypot(0.8, 0.8) * bound, rel=1e-5)


def test_range_checks_accept_the_edges_of_their_ranges(checker, motion):
    motion[:, MotionDim.TENSION] = np.linspace(0.0, 1.0, motion.shape[0])
    motion[:, MotionDim.MOMENTUM] = 0.0
    motion[:, MotionDim.STABILITY] = 1.0
    assert check(checker, motion).passed
