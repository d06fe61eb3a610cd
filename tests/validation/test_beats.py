"""Beat Alignment Score and kinematic beats: hand-computed values and literature parity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import gaussian_filter
from scipy.signal import argrelextrema

from cc_motiongen.contract import time_derivative
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.beats import (
    KINEMATIC_SMOOTH_S,
    beat_alignment,
    beat_alignment_batch,
    beat_alignment_score,
    event_distances,
    kinematic_beats,
    local_maxima,
    nearest_distance,
)
from selection_latents import Song

MOTION = np.array([0.0, 1.0])
MUSIC = np.array([0.1, 0.5, 1.0])


def aist_alignment_score(music_beats: np.ndarray, motion_beats: np.ndarray, sigma: float):
    """AIST++/FACT's reference loop (frames): every motion beat to its nearest music beat."""
    scores = []
    for m in motion_beats:
        d = np.min(np.abs(music_beats - m))
        scores.append(math.exp(-(d**2) / 2 / sigma**2))
    return sum(scores) / len(scores)


def bailando_ba_score(music_beats: np.ndarray, motion_beats: np.ndarray, sigma: float):
    """Bailando's reference loop (frames): every music beat to its nearest motion beat."""
    ba = 0.0
    for b in music_beats:
        ba += math.exp(-np.min((motion_beats - b) ** 2) / 2 / sigma**2)
    return ba / len(music_beats)


def test_identical_beat_lists_score_one_in_both_directions():
    beats = np.array([0.25, 0.75, 1.3, 2.0])
    for direction in ("music_to_motion", "motion_to_music"):
        assert beat_alignment_score(beats, beats, 0.05, direction) == 1.0


def test_music_to_motion_matches_hand_computed_value():
    expected = (math.exp(-0.5) + math.exp(-12.5) + 1.0) / 3
    assert beat_alignment_score(MOTION, MUSIC, 0.1, "music_to_motion") == pytest.approx(expected)


def test_motion_to_music_matches_hand_computed_value():
    expected = (math.exp(-0.5) + 1.0) / 2
    assert beat_alignment_score(MOTION, MUSIC, 0.1, "motion_to_music") == pytest.approx(expected)


def test_unsorted_input_gives_the_same_score():
    a = beat_alignment_score(MOTION[::-1], MUSIC[::-1], 0.1, "music_to_motion")
    assert a == beat_alignment_score(MOTION, MUSIC, 0.1, "music_to_motion")


@pytest.mark.parametrize("direction", ["music_to_motion", "motion_to_music"])
def test_empty_lists_score_zero(direction):
    assert beat_alignment_score(np.array([]), MUSIC, 0.1, direction) == 0.0
    assert beat_alignment_score(MOTION, np.array([]), 0.1, direction) == 0.0


def test_bad_direction_and_sigma_are_refused():
    with pytest.raises(ValueError, match="music_to_motion"):
        beat_alignment_score(MOTION, MUSIC, 0.1, "both")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sigma"):
        beat_alignment_score(MOTION, MUSIC, 0.0, "music_to_motion")


@settings(max_examples=60, deadline=None)
@given(
    music=st.lists(st.integers(0, 600), min_size=1, max_size=20, unique=True),
    motion=st.lists(st.integers(0, 600), min_size=1, max_size=20, unique=True),
)
def test_parity_with_the_published_reference_loops(music, motion):
    """AIST++ and Bailando compute in frames at 60 fps with sigma = 3 frames."""
    fps, sigma_frames = 60.0, 3.0
    mu, mo = np.array(music, float), np.array(motion, float)
    ours_m2d = beat_alignment_score(mo / fps, mu / fps, sigma_frames / fps, "motion_to_music")
    ours_d2m = beat_alignment_score(mo / fps, mu / fps, sigma_frames / fps, "music_to_motion")
    assert ours_m2d == pytest.approx(aist_alignment_score(mu, mo, sigma_frames), abs=1e-12)
    assert ours_d2m == pytest.approx(bailando_ba_score(mu, mo, sigma_frames), abs=1e-12)


def test_kinematic_beats_follow_the_literature_pipeline(make_motion):
    """Minima of the Gaussian-smoothed speed, as scipy's gaussian_filter + argrelextrema."""
    fps = 60.0
    m = make_motion(frames=480, fps=fps)
    speed = np.linalg.norm(time_derivative(m[:, MotionDim.POSITION], fps), axis=1)
    reference = argrelextrema(gaussian_filter(speed, KINEMATIC_SMOOTH_S * fps), np.less)[0]
    assert np.array_equal(kinematic_beats(m, fps), reference / fps)


def test_kinematic_beats_sit_on_the_speed_dips(make_motion, song):
    beats = kinematic_beats(make_motion(), 30.0)
    expected = song.beats(8.0)[1:-1]  # interior beats; the dips are where the dancer slows
    assert len(beats) >= len(expected) - 1
    assert np.max(nearest_distance(beats, expected)) < 0.1


def test_beat_alignment_reports_both_directions_with_sigma_and_fps(make_motion, make_condition):
    result = beat_alignment(make_motion(), 30.0, make_condition(), 0.1)
    assert result.sigma_s == 0.1 and result.fps == 30.0
    assert result.music_to_motion > 0.8 and result.motion_to_music > 0.8
    shifted = beat_alignment(make_motion(Song(beat0=0.25)), 30.0, make_condition(), 0.1)
    assert shifted.music_to_motion < 0.3 and shifted.motion_to_music < 0.3


def test_beat_alignment_batch_equals_single(make_motion, make_condition):
    batch = np.stack([make_motion(Song(beat0=b), seed=i) for i, b in enumerate((0, 0.1, 0.25))])
    batch[2, 5, 0] = np.nan
    cond = make_condition()
    results = beat_alignment_batch(batch, 30.0, cond, 0.1)
    assert results == [beat_alignment(m, 30.0, cond, 0.1) for m in batch]
    assert results[2].music_to_motion == 0.0 and results[2].motion_to_music == 0.0


@settings(max_examples=60, deadline=None)
@given(
    mask=st.lists(st.lists(st.booleans(), min_size=12, max_size=12), min_size=1, max_size=4),
    query=st.lists(st.floats(-0.2, 0.6, allow_nan=False), min_size=1, max_size=6),
)
def test_event_distances_match_brute_force(mask, query):
    fps = 20.0
    m, q = np.array(mask), np.array(query)
    got = event_distances(m, fps, q)
    for n in range(m.shape[0]):
        times = np.flatnonzero(m[n]) / fps
        want = (
            np.min(np.abs(q[:, None] - times[None]), axis=1)
            if times.size
            else np.full(q.size, np.inf)
        )
        np.testing.assert_allclose(got[n], want, atol=1e-12)


def test_local_maxima_finds_prominent_peaks_only():
    x = np.array([[0.0, 1.0, 0.0, 0.05, 0.0, 0.0, 2.0, 2.0, 0.0, 0.0]])
    peaks = np.flatnonzero(local_maxima(x, half_window=1, prominence=0.5)[0])
    assert peaks.tolist() == [1, 6]  # the 0.05 ripple is not an accent; a plateau counts once
