"""The assessor (inference/select.py): motion -> checked, scored candidates with their Beat
Alignment Score; the keep-or-discard rule of a refinement. Real checker, scorer and refiner on
the fixtures' motion."""

from __future__ import annotations

import numpy as np
from inference_fixtures import FPS, SANITY, condition, good_motion

from cc_motiongen.config import RefineConfig, load_settings
from cc_motiongen.contract import time_derivative
from cc_motiongen.inference.proximal import ProximalRefiner
from cc_motiongen.inference.select import Assessor, decide, rank_candidates
from cc_motiongen.model.projection import channel_scale
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.beats import beat_alignment_batch
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

SETTINGS = load_settings()
BAS_SIGMA = 0.1


def assessor(margin: float = 0.02, scale: np.ndarray | None = None) -> Assessor:
    refine = RefineConfig(steps=20, score_margin=margin)
    return Assessor(
        SanityChecker(SANITY),
        MusicalityScorer(SETTINGS.musicality),
        ProximalRefiner(refine, SANITY),
        fps=FPS,
        config=refine,
        bas_sigma=BAS_SIGMA,
        scale=scale,
    )


def test_candidates_are_checked_scored_when_passing_and_all_beat_aligned() -> None:
    good = good_motion()
    bad = good.copy()
    bad[:, MotionDim.VELOCITY] *= 1.5  # stated velocity no longer the derivative of position
    motions = np.stack([bad, good])
    judge, cond = assessor(), condition()
    found = judge.candidates(motions, [7, 8], cond)
    assert [c.index for c in found] == [0, 1] and [c.seed for c in found] == [7, 8]
    assert not found[0].sanity.passed and found[0].score is None
    assert found[1].sanity.passed and found[1].score is not None
    expected = beat_alignment_batch(motions, FPS, cond, BAS_SIGMA)
    assert [c.beat_alignment for c in found] == list(expected)
    # reports given are used as they are (the round loop checked already); indices kept
    reports = judge.check(motions, cond)
    again = judge.candidates(motions[1:], [8], cond, reports[1:], [5])
    assert again[0].index == 5 and again[0].score == found[1].score
    assert rank_candidates(found)[0].seed == 8


def _energy_in_velocity_only() -> np.ndarray:
    """Passes every check, but its energy match lives in a stated velocity that is 8% off
    the derivative of a constant-speed circle: refinement would flatten the speed."""
    motion = good_motion().astype(np.float64)
    t = np.arange(len(motion)) / FPS
    angle = 2 * np.pi * 0.25 * t
    motion[:, MotionDim.POSITION] = np.stack([np.cos(angle), 0 * t, np.sin(angle)], 1)
    swell = 1 + 0.2 * (0.6 + 0.4 * np.sin(2 * np.pi * 0.2 * t) - 0.6)
    motion[:, MotionDim.VELOCITY] = (
        time_derivative(motion[:, MotionDim.POSITION], FPS) * swell[:, None]
    )
    motion[:, MotionDim.ACCELERATION] = time_derivative(motion[:, MotionDim.VELOCITY], FPS)
    return motion.astype(np.float32)


def test_refinement_that_costs_more_than_the_margin_is_discarded() -> None:
    motion = _energy_in_velocity_only()
    # A metric in which velocity and acceleration vary far more than position (as in data with
    # fast small motions): the nearest coherent motion keeps the circle and flattens the speed.
    scale = channel_scale(motion, None)
    scale[MotionDim.VELOCITY] *= 1e3
    scale[MotionDim.ACCELERATION] *= 1e3
    margin = 0.02
    judge = assessor(margin, scale)
    candidate = judge.candidates(motion[None], [7], condition())[0]
    assert candidate.sanity.passed and candidate.score is not None
    outcome = judge.refine(candidate, condition())
    assert outcome.record.passed_after  # refinement alone would be plausible ...
    assert outcome.record.score_after < outcome.record.score_before - margin  # ... less musical
    assert not outcome.record.accepted and "margin" in outcome.record.reason
    assert outcome.candidate is candidate  # kept unrefined, bit for bit


def test_an_accepted_refinement_is_assessed_again() -> None:
    """A failing candidate made to pass: the kept candidate has the refined motion's own
    checks, score and Beat Alignment Score, its index and seed."""
    bad = good_motion()
    bad[:, MotionDim.VELOCITY] *= 1.5
    judge, cond = assessor(), condition()
    candidate = judge.candidates(bad[None], [7], cond, None, [3])[0]
    outcome = judge.refine(candidate, cond)
    kept = outcome.candidate
    assert outcome.record.accepted and kept.sanity.passed and kept.score is not None
    assert (kept.index, kept.seed) == (3, 7)
    fresh = judge.candidates(kept.motion[None], [7], cond)[0]
    assert kept.beat_alignment == fresh.beat_alignment and kept.score == fresh.score


def test_memo_refines_a_candidate_once_per_condition() -> None:
    bad = good_motion()
    bad[:, MotionDim.VELOCITY] *= 1.5
    judge, cond = assessor(), condition()
    judge.memo = {}
    candidate = judge.candidates(bad[None], [7], cond)[0]
    first = judge.refine(candidate, cond)
    assert judge.refine(candidate, cond) is first and len(judge.memo) == 1
    assert judge.refine(candidate, condition()) is not first


def test_decide_rules() -> None:
    assert decide(True, 0.5, False, None, 1.0) == (False, "refined motion fails the sanity checks")
    assert decide(False, None, True, 0.1, 0.0)[0]
    assert decide(True, 0.5, True, 0.49, 0.02)[0]
    assert not decide(True, 0.5, True, 0.47, 0.02)[0]
