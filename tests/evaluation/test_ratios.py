"""Ratios of set medians (evaluation/ratios.py): the units and a bundled model that travels."""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.data.latents import assemble_latent, quat_from_rotvec
from cc_motiongen.evaluation.ratios import QUANTITIES, median_ratios, metric_name

FPS = 30.0


def walker(speed: float, turn: float, tension: float, frames: int = 120) -> np.ndarray:
    """A root walking a circle at ``speed`` m/s, turning at ``turn`` rad/s."""
    t = np.arange(frames) / FPS
    radius = speed / turn
    position = np.stack([radius * np.sin(turn * t), 0 * t, radius * np.cos(turn * t)], axis=1)
    quat = quat_from_rotvec(np.stack([0 * t, turn * t, 0 * t], axis=1))
    ones = np.ones(frames)
    return assemble_latent(position, quat, tension * ones, ones, 0.5 * ones, 0 * t, FPS)


def test_a_dancer_at_half_the_speed_and_the_turn_rate_scores_half() -> None:
    truth = [walker(0.4 + 0.01 * k, 1.0, 0.5) for k in range(6)]
    generated = [[walker(0.2 + 0.005 * k, 0.5, 0.6)] for k in range(6)]
    ratios = median_ratios(generated, truth, FPS, seed=0, paired=True)
    assert set(ratios) == {metric_name(q) for q in QUANTITIES}
    assert ratios["root_speed_ratio"].value == pytest.approx(0.5, rel=1e-3)
    assert ratios["turn_rate_ratio"].value == pytest.approx(0.5, rel=1e-3)
    assert ratios["channel_median_ratio.tension"].value == pytest.approx(1.2, rel=1e-4)
    assert ratios["channel_median_ratio.momentum"].value == pytest.approx(1.0)
    assert ratios["root_speed_ratio"].n == 6
    speed = ratios["root_speed_ratio"]
    assert speed.low <= speed.value <= speed.high
    itself = median_ratios([[m] for m in truth], truth, FPS, seed=0, paired=True)
    assert all(e.value == pytest.approx(1.0) for e in itself.values())


def test_a_static_dancer_scores_zero_against_a_reference_set() -> None:
    still = walker(1e-9, 1e-9, 0.5)
    reference = [walker(0.4, 1.0, 0.5), walker(0.3, 0.8, 0.5)]
    ratios = median_ratios([[still], [still]], reference, FPS, seed=0, paired=False)
    assert ratios["root_speed_ratio"].value == pytest.approx(0.0, abs=1e-6)
    assert ratios["turn_rate_ratio"].value == pytest.approx(0.0, abs=1e-6)
