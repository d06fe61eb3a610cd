"""The viewer-beat benchmark's measurement on hand cases: BAS, its chance level, the
speed-minimum detector and the BVH reader (bvhio)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from bench_viewer_beats import (
    BAS_SIGMA_S,
    bas,
    chance_bas,
    dip_lag,
    kinematic_beats,
    read_bvh,
    resample,
)


def test_kinematic_beats_exactly_on_the_music_beats_score_one() -> None:
    beats = np.arange(0.0, 10.0, 0.5)
    assert bas(beats, beats) == pytest.approx(1.0)
    assert bas(beats, beats + 0.01) == pytest.approx(np.exp(-(0.01**2) / (2 * BAS_SIGMA_S**2)))


def test_half_a_beat_late_scores_the_gaussian_at_half_a_period() -> None:
    period = 0.2
    kinematic = np.arange(0.0, 10.0, period)
    score = bas(kinematic + period / 2, kinematic)
    expected = np.exp(-((period / 2) ** 2) / (2 * BAS_SIGMA_S**2))  # exp(-2)
    assert score == pytest.approx(expected, rel=1e-6)
    assert bas(kinematic + period / 4, kinematic) > score


def test_dip_lag_is_signed_early_negative() -> None:
    beats = np.arange(0.0, 10.0, 0.5)
    assert dip_lag(beats - 0.1, beats) == pytest.approx(-0.1)
    assert dip_lag(beats + 0.05, beats) == pytest.approx(0.05)


def test_no_kinematic_beats_scores_zero_and_no_music_beats_is_undefined() -> None:
    assert bas(np.array([1.0, 2.0]), np.array([])) == 0.0
    assert np.isnan(bas(np.array([]), np.array([1.0])))


def test_chance_of_a_regular_grid_is_the_gaussian_area_over_the_period() -> None:
    period, duration = 0.5, 20.0
    grid = np.arange(0.0, duration, period)
    expected = BAS_SIGMA_S * np.sqrt(2 * np.pi) / period  # sigma << period
    assert chance_bas(grid, grid, duration, shifts=1000) == pytest.approx(expected, rel=0.05)
    assert bas(grid, grid) > 3 * chance_bas(grid, grid, duration)


def speed_dipping_trajectory(period: float, seconds: float, fps: float) -> np.ndarray:
    """(F, 3, 3): three joints moving along x at speed 1 - cos(2 pi t / period), which is
    zero exactly at every multiple of the period and 2 half-way between."""
    t = np.arange(round(seconds * fps)) / fps
    x = t - np.sin(2 * np.pi * t / period) * period / (2 * np.pi)
    joints = np.zeros((t.size, 3, 3))
    joints[:, :, 0] = x[:, None]
    joints[:, :, 1] = np.array([0.0, 0.5, 1.7])  # offsets do not change the speed
    return joints


def test_speed_minima_at_30_fps_resampled_fall_on_the_dips() -> None:
    period = 0.5
    at30 = speed_dipping_trajectory(period, 8.0, 30.0)
    at60 = resample(at30, 30.0)
    assert at60.shape == (2 * (at30.shape[0] - 1) + 1, 3, 3)
    found = kinematic_beats(at60)
    dips = np.arange(period, 7.9, period)  # every dip but the one at 0 s, ties included
    assert found.size == dips.size
    np.testing.assert_allclose(found, dips, atol=1.0 / 60)
    assert bas(dips, found) > 0.95


def test_one_slowing_in_a_steady_acceleration_is_one_beat() -> None:
    t = np.arange(240) / 60.0
    speed = 1.0 + 0.05 * t - 0.9 * np.exp(-((t - 2.0) ** 2) / (2 * 0.1**2))  # slows at 2 s
    x = np.cumsum(speed) / 60.0
    joints = np.zeros((t.size, 2, 3))
    joints[:, :, 2] = x[:, None]
    found = kinematic_beats(joints)
    assert found.size == 1 and abs(found[0] - 2.0) < 1.0 / 60


BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 0 0 0
1 90 0 0 0 0 0 0 0
2 90 0 0 0 0 90 0 0
"""


def test_read_bvh_gives_world_positions_and_the_frame_rate(tmp_path: Path) -> None:
    path = tmp_path / "two.bvh"
    path.write_text(BVH)
    positions, fps = read_bvh(path)
    assert fps == pytest.approx(30.0, rel=1e-4)
    assert positions.shape == (3, 2, 3)  # the end site left out
    np.testing.assert_allclose(positions[:, 0], [[0, 90, 0], [1, 90, 0], [2, 90, 0]], atol=1e-4)
    np.testing.assert_allclose(positions[1, 1], [1, 100, 0], atol=1e-4)
    np.testing.assert_allclose(positions[2, 1], [2, 100, 0], atol=1e-4)  # its own rotation
