"""Core types: the MotionDim table, AudioFeatures stacking, resampling, the derivative contract."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import AudioFeatures, MotionDim, MotionTrajectory, PhraseData, resample_time


def _features(frames: int = 10, zcr: bool = False, dtype: type = np.float32) -> AudioFeatures:
    rng = np.random.default_rng(0)
    return AudioFeatures(
        mel=rng.normal(size=(frames, 128)).astype(dtype),
        chroma=rng.random((frames, 12)).astype(dtype),
        mfcc=rng.normal(size=(frames, 20)).astype(dtype),
        rms=rng.random(frames).astype(dtype),
        spectral_centroid=rng.random(frames).astype(dtype),
        onset_strength=rng.random(frames).astype(dtype),
        zcr=rng.random(frames).astype(dtype) if zcr else None,
        fps=22050 / 512,
    )


def test_motion_dim_groups_are_contiguous_and_cover_25_channels() -> None:
    groups = list(MotionDim.GROUPS.values())
    assert groups[0].start == 0
    for before, after in itertools.pairwise(groups):
        assert before.stop == after.start
    assert groups[-1].stop == MotionDim.CHANNELS == 25
    sizes = {name: s.stop - s.start for name, s in MotionDim.GROUPS.items()}
    assert sizes == {
        "position": 3,
        "velocity": 3,
        "acceleration": 3,
        "quaternion": 4,
        "angular_velocity": 3,
        "tension": 1,
        "momentum": 1,
        "curvature": 3,
        "stability": 1,
        "phase": 1,
        "reserved": 2,
    }
    assert (MotionDim.TENSION, MotionDim.MOMENTUM, MotionDim.STABILITY, MotionDim.PHASE) == (
        16,
        17,
        21,
        22,
    )


def test_trajectory_accessors_follow_the_table() -> None:
    data = np.tile(np.arange(25, dtype=np.float32), (4, 1))
    traj = MotionTrajectory(data, fps=30.0)
    assert traj.position[0].tolist() == [0, 1, 2]
    assert traj.quaternion[0].tolist() == [9, 10, 11, 12]
    assert traj.phase[0] == 22
    assert traj.duration == pytest.approx(4 / 30)
    with pytest.raises(ShapeError, match=r"\(F, 25\)"):
        MotionTrajectory(np.zeros((4, 24)), fps=30.0)


@pytest.mark.parametrize(("zcr", "width"), [(False, 163), (True, 164)])
def test_stack_width(zcr: bool, width: int) -> None:
    stacked = _features(zcr=zcr).stack()
    assert stacked.shape == (10, width)
    assert stacked.dtype == np.float32
    back = AudioFeatures.from_stacked(stacked, fps=43.0)
    np.testing.assert_array_equal(back.rms, stacked[:, AudioFeatures.RMS])


def test_stack_names_the_bad_field() -> None:
    f = _features()
    with pytest.raises(DataError, match="onset_strength"):
        AudioFeatures(**{**f.__dict__, "onset_strength": np.zeros(9, np.float32)}).stack()
    bad = f.rms.copy()
    bad[3] = np.nan
    with pytest.raises(DataError, match="key: rms"):
        AudioFeatures(**{**f.__dict__, "rms": bad}).stack()
    with pytest.raises(DataError, match="key: chroma"):
        AudioFeatures(**{**f.__dict__, "chroma": np.zeros((10, 12), np.int32)}).stack()


def test_to_training_sample_resamples_a_linear_ramp_exactly() -> None:
    frames_audio, frames_motion = 43, 30
    ramp = np.linspace(0.0, 1.0, frames_audio, dtype=np.float64)
    f = _features(frames_audio, dtype=np.float64)
    f = AudioFeatures(**{**f.__dict__, "rms": ramp})
    phrase = PhraseData(
        track_id="t",
        phrase_id="p",
        audio=f,
        motion=np.zeros((frames_motion, 25), np.float32),
        tempo=120.0,
        beat_times=np.array([0.0, 0.5]),
        bar_times=np.array([0.0]),
        duration=1.0,
    )
    motion, audio = phrase.to_training_sample()
    assert motion.shape == (30, 25)
    assert audio.shape == (30, 163)
    np.testing.assert_allclose(audio[:, AudioFeatures.RMS], np.linspace(0, 1, 30), atol=1e-6)


def test_inference_phrase_has_no_training_sample() -> None:
    phrase = PhraseData("t", "p", _features(), None, None, np.array([]), np.array([]), 1.0)
    with pytest.raises(DataError, match="no motion"):
        phrase.to_training_sample()
    assert phrase.to_condition().features.shape == (10, 163)


def test_resample_identity_and_constant() -> None:
    x = np.random.default_rng(1).normal(size=(7, 3))
    np.testing.assert_array_equal(resample_time(x, 7), x)
    np.testing.assert_allclose(resample_time(np.ones((5, 2)), 11), np.ones((11, 2)))
