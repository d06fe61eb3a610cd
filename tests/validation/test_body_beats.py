"""The beat as a viewer sees it: body BAS, its chance level, PFC and the skate test by hand."""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.errors import ShapeError
from cc_motiongen.validation.body_beats import (
    BODY_SIGMA_S,
    body_beats,
    body_kinematic_beats,
    chance_level,
    foot_skate,
    physical_foot_contact,
)

FPS = 60.0
PERIOD = 0.5


def body_dipping_at(dips: np.ndarray, seconds: float = 8.0, fps: float = FPS) -> np.ndarray:
    """``(F, 3, 3)`` three joints moving along x, their speed 1 - 0.8 cos^2: zero-slope dips
    exactly at ``dips`` (every ``PERIOD``), so the kinematic beats are ``dips``."""
    t = np.arange(round(seconds * fps)) / fps
    phase = 2 * np.pi * (t - dips[0]) / PERIOD
    x = 0.6 * t - 0.8 * PERIOD * np.sin(phase) / (4 * np.pi)  # the integral of the speed
    joints = np.zeros((t.size, 3, 3))
    joints[:, :, 0] = x[:, None] + np.arange(3)[None, :]
    return joints


def test_speed_dips_on_the_beats_score_one_and_half_a_beat_off_scores_the_least() -> None:
    beats = np.arange(0.25, 7.8, PERIOD)
    on = body_beats(body_dipping_at(beats), FPS, beats)
    assert on.music_to_motion == pytest.approx(1.0, abs=1e-3)
    assert on.motion_to_music == pytest.approx(1.0, abs=1e-3)
    assert on.beats_per_s == pytest.approx(beats.size / 8.0, abs=0.13)
    shifts = np.linspace(0.0, PERIOD, 11)
    scores = [body_beats(body_dipping_at(beats + s), FPS, beats).music_to_motion for s in shifts]
    expected_min = np.exp(-((PERIOD / 2) ** 2) / (2 * BODY_SIGMA_S**2))  # every beat 0.25 s off
    assert int(np.argmin(scores)) == 5  # half a beat
    assert scores[5] == pytest.approx(expected_min, abs=1e-3)
    assert on.chance < 0.5 < on.music_to_motion


def test_the_chance_level_of_random_beats_is_the_analytic_one() -> None:
    """Motion beats every 0.5 s shifted uniformly: the distance to the nearest is uniform on
    [0, 0.25], so the chance level is the mean of the Gaussian over it."""
    music = np.arange(0.0, 20.0, 0.37)  # unrelated to the motion's grid
    motion = np.arange(0.0, 20.0, PERIOD)
    sigma = 0.05
    d = np.linspace(0.0, PERIOD / 2, 100001)
    analytic = np.exp(-(d**2) / (2 * sigma**2)).mean()
    got = chance_level(motion, music, 20.0, sigma, shifts=4000)
    assert got == pytest.approx(analytic, abs=0.01)
    assert chance_level(motion, np.array([]), 20.0, sigma) == 0.0


def test_kinematic_beats_are_the_smoothed_speed_minima() -> None:
    beats = np.arange(0.25, 7.8, PERIOD)
    found = body_kinematic_beats(body_dipping_at(beats), FPS)
    np.testing.assert_allclose(found, beats[: found.size], atol=1.01 / FPS)
    assert found.size == beats.size


def feet(sliding: bool, frames: int = 90) -> np.ndarray:
    """``(F, 5, 3)`` joints: root, left ankle/toe, right ankle/toe at 30 fps; the root sways
    (an acceleration), the left foot planted, the right foot planted or sliding 2 cm a frame."""
    t = np.arange(frames) / 30.0
    j = np.zeros((frames, 5, 3))
    j[:, 0] = np.stack([0.1 * np.sin(2 * np.pi * t), 0.9 + 0.0 * t, 0.0 * t], 1)
    j[:, 1] = (0.1, 0.06, 0.0)
    j[:, 2] = (0.1, 0.02, 0.12)
    j[:, 3] = (-0.1, 0.06, 0.0)
    j[:, 4] = (-0.1, 0.02, 0.12)
    if sliding:
        j[:, 3:5, 2] += 0.02 * np.arange(frames)[:, None]
        j[:, 1:3, 0] += 0.015 * np.arange(frames)[:, None]
    return j


def test_pfc_and_the_skate_ratio_of_a_planted_and_a_sliding_foot() -> None:
    planted, sliding = feet(False), feet(True)
    args = dict(ankles=(1, 3), toes=(2, 4))
    assert physical_foot_contact(planted, 30.0, root=0, **args) == 0.0
    # both feet slide: min(|Δankle|, |Δtoe|) is 0.015 m (left) and 0.02 m (right) every frame
    p = sliding
    dt = 1 / 30.0
    accel = np.linalg.norm(np.diff(p[:, 0], n=2, axis=0) / dt**2, axis=1)
    expected = np.mean(0.015 * 0.02 * accel / accel.max()) * 1e4
    assert physical_foot_contact(sliding, 30.0, root=0, **args) == pytest.approx(expected)
    still = foot_skate(planted, 30.0, **args)
    assert still.contact_frames == 2 * 89 and still.ratio == 0.0
    moving = foot_skate(sliding, 30.0, **args)
    assert moving.contact_frames == 2 * 89 and moving.ratio == 1.0
    lifted = sliding.copy()
    lifted[:, 3:5, 1] += 0.1  # the right foot in the air: not in contact, so not sliding
    assert foot_skate(lifted, 30.0, **args).contact_frames == 89
    # at 60 fps the same motion is resampled to 30 fps first: the same verdict
    sixty = np.repeat(planted, 2, axis=0)[:-1]
    assert foot_skate(sixty, 60.0, **args).ratio == 0.0


def test_bad_joint_arrays_are_refused() -> None:
    with pytest.raises(ShapeError, match="joints"):
        body_beats(np.zeros((10, 3)), FPS, np.array([0.1]))
    bad = np.zeros((10, 2, 3))
    bad[3, 1, 0] = np.nan
    with pytest.raises(ShapeError, match="finite"):
        body_beats(bad, FPS, np.array([0.1]))


def decoded_body(z: np.ndarray, fps: float = 30.0) -> np.ndarray:
    """``(F, 24, 3)`` SMPL's 24 joints of the body the decoder gives for latent ``z``."""
    from cc_motiongen.render.decode import decode_motion
    from cc_motiongen.render.smpl import smpl24_joints

    motion = decode_motion(z, fps)
    return smpl24_joints(motion.joints, motion.skeleton)


def test_the_decoded_ground_truth_of_the_builtin_corpus_is_on_the_beat(builtin_corpus) -> None:
    """Ground truth of three tracks (three accent styles), decoded: the body's speed minima fall
    on the music's beats, on average at least 0.1 above the chance level of the same beats
    shifted at random (the decoder's time warp puts the capture's kinematic beats on the
    latent's). Each phrase alone may fall short: a capture's pace cannot always be warped to
    the latent's within 0.8-1.25x."""
    full = [p for p in builtin_corpus if p.motion is not None and p.duration >= 6.0]
    picked = [next(p for p in full if p.track_id == f"synth-{k:04d}") for k in range(3)]
    scores = [body_beats(decoded_body(p.motion), 30.0, p.beat_times) for p in picked]
    above = [s.music_to_motion - s.chance for s in scores]
    assert np.mean(above) >= 0.1, scores
    assert np.mean([s.motion_to_music - s.chance for s in scores]) >= 0.1, scores
