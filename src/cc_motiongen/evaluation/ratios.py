"""How far the returned motion's typical values are from the data's: ratios of set medians.

FID and Div compare distributions of hand-made features; they do not say in plain units whether
a dancer travels and turns as much as the data's. These metrics do: for each quantity a phrase's
median over its frames, the *set median* the median of those over phrases, and the metric the
set median of the returned motions over that of the ground truth (1 is the data's; 0.1 a dancer
who barely leaves the spot). Quantities, per frame of an ``(F, 25)`` latent at ``fps``:

* ``root_speed``: horizontal root speed, ``|(p_x, p_z)[t+1] - (p_x, p_z)[t]| * fps`` (m/s);
* ``turn_rate``: the rotation angle between consecutive root quaternions times fps (rad/s,
  ``motion_features.angular_speed``, sign-flip invariant);
* ``tension``, ``momentum``, ``stability``: the channels themselves.

Metric names: ``root_speed_ratio``, ``turn_rate_ratio``, ``channel_median_ratio.<channel>``.
A phrase drawn with several seeds counts once (its seeds' phrase medians averaged). Intervals:
a percentile bootstrap over phrases (:func:`stats.bootstrap_statistic`); with paired ground
truth (the same phrases' motion) the pairs are resampled together, against a reference set (no
ground truth for the music) the reference's set median is held fixed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cc_motiongen.evaluation.motion_features import angular_speed
from cc_motiongen.evaluation.stats import Estimate, bootstrap_statistic
from cc_motiongen.types import MotionDim

CHANNELS = {
    "tension": MotionDim.TENSION,
    "momentum": MotionDim.MOMENTUM,
    "stability": MotionDim.STABILITY,
}
QUANTITIES = ("root_speed", "turn_rate", *CHANNELS)


def metric_name(quantity: str) -> str:
    """The evaluate metric of a quantity's ratio."""
    if quantity in CHANNELS:
        return f"channel_median_ratio.{quantity}"
    return f"{quantity}_ratio"


def frame_values(motion: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """Per-frame values of every quantity of one ``(F, 25)`` motion (``F >= 2``)."""
    horizontal = motion[:, [0, 2]].astype(np.float64)
    speed = np.linalg.norm(np.diff(horizontal, axis=0), axis=1) * fps  # (F - 1,)
    turn = angular_speed(motion[None].astype(np.float64), fps)[0]  # (F - 1,)
    values = {"root_speed": speed, "turn_rate": turn}
    return values | {name: motion[:, c].astype(np.float64) for name, c in CHANNELS.items()}


def phrase_medians(motions: Sequence[np.ndarray], fps: float) -> np.ndarray:
    """``(len(motions), Q)``: each motion's median of every quantity (``QUANTITIES`` order)."""
    rows = []
    for motion in motions:
        values = frame_values(motion, fps)
        rows.append([float(np.median(values[q])) for q in QUANTITIES])
    return np.asarray(rows, dtype=np.float64).reshape(len(rows), len(QUANTITIES))


def median_ratios(
    generated: Sequence[Sequence[np.ndarray]],
    truth: Sequence[np.ndarray],
    fps: float,
    seed: int,
    paired: bool,
) -> dict[str, Estimate]:
    """Every ratio of set medians: ``generated[i]`` holds phrase i's returned motions (one per
    seed); ``truth`` is the same phrases' ground truth (``paired``) or a reference set."""
    gen = np.stack([phrase_medians(g, fps).mean(axis=0) for g in generated])  # (n, Q)
    real = phrase_medians(truth, fps)
    if paired and len(real) != len(gen):
        raise ValueError(f"paired ground truth needs {len(gen)} phrases, found {len(real)}")
    out = {}
    for k, quantity in enumerate(QUANTITIES):

        def ratio(idx: np.ndarray, k: int = k) -> float:
            below = np.median(real[idx, k] if paired else real[:, k])
            return float(np.median(gen[idx, k]) / below) if below > 0 else float("nan")

        out[metric_name(quantity)] = bootstrap_statistic(ratio, len(gen), seed=seed)
    return out
