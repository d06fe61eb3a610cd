"""The smoothing stage of refinement reads jerk as the sanity checker does.

A 1 mm jitter at the Nyquist rate (every other frame) is the residue the stage exists to remove;
its third difference is ``8 mm * fps**3`` on every frame (216 m/s^3 at 30 fps), while the
derivative taken three times (central differences) reads it as zero inside the clip.
"""

from __future__ import annotations

import numpy as np
from inference_fixtures import FPS, SANITY, good_motion

from cc_motiongen.contract import time_derivative
from cc_motiongen.inference.smoothing import SIGMAS_S, jerk_values, least_smoothing
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.sanity import SanityChecker

JITTER_M = 1e-3


def nyquist_jitter(frames: int = 120) -> np.ndarray:
    """The valid fixture motion with a 1 mm jitter at the Nyquist rate added to its x position
    (velocity and acceleration its derivatives, so only jerk can fail)."""
    motion = good_motion(frames).astype(np.float64)
    motion[:, 0] += JITTER_M * (-1.0) ** np.arange(frames)
    motion[:, MotionDim.VELOCITY] = time_derivative(motion[:, MotionDim.POSITION], FPS)
    motion[:, MotionDim.ACCELERATION] = time_derivative(motion[:, MotionDim.VELOCITY], FPS)
    return motion


def checker_jerk(motion: np.ndarray) -> tuple[float, float]:
    values = SanityChecker(SANITY).measure(motion[None].astype(np.float32), FPS, None)
    return float(values["jerk_max"][0]), float(values["jerk_percentile"][0])


def test_the_stage_reads_a_nyquist_jitter_as_the_checker_does() -> None:
    jitter = np.zeros((64, 3))
    jitter[:, 0] = JITTER_M * (-1.0) ** np.arange(64)
    still = np.zeros((64, MotionDim.CHANNELS))
    still[:, MotionDim.POSITION] = jitter
    expected = 8 * JITTER_M * FPS**3  # 216 m/s^3 on every frame
    stage = jerk_values(jitter, FPS, SANITY.jerk_quantile)
    np.testing.assert_allclose(stage, (expected, expected), rtol=1e-9)
    np.testing.assert_allclose(checker_jerk(still), stage, rtol=1e-6)
    motion = nyquist_jitter()
    np.testing.assert_allclose(
        jerk_values(motion[:, MotionDim.POSITION], FPS, SANITY.jerk_quantile),
        checker_jerk(motion),
        rtol=1e-5,
    )


def test_the_stage_smooths_a_jitter_the_checker_fails() -> None:
    """Bounds below the jitter's 216 m/s^3 (and above the clean motion's jerk): the stage must
    not stop unsmoothed (the three-times-derivative read 27 at most and 0 inside), and what it
    returns passes the checker's jerk bounds."""
    sanity = SANITY.model_copy(update={"jerk_max": 150.0, "jerk_percentile": 100.0})
    motion = nyquist_jitter()
    assert max(checker_jerk(good_motion().astype(np.float64))) < 100.0
    assert min(checker_jerk(motion)) > sanity.jerk_max
    smoothed, width = least_smoothing(motion, FPS, sanity)
    assert width > SIGMAS_S[0]
    jerk_max, jerk_percentile = checker_jerk(smoothed)
    assert jerk_max <= sanity.jerk_max and jerk_percentile <= sanity.jerk_percentile
