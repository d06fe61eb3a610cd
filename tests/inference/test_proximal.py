"""The proximal refiner: projections and repairs, each refinement assessed as the sampler's
assessor assesses it (inference/select.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from inference_fixtures import FPS, SANITY, TEMPO, condition, good_motion

from cc_motiongen.config import RefineConfig, SanityConfig, load_settings
from cc_motiongen.contract import derivative_operator, time_derivative
from cc_motiongen.inference.proximal import ProximalRefiner
from cc_motiongen.inference.select import Assessor, RefinementOutcome, max_change
from cc_motiongen.model.projection import CoherentPath, channel_scale
from cc_motiongen.types import Candidate, MotionDim
from cc_motiongen.validation.beats import beat_alignment
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

SETTINGS = load_settings()
STATED_DISTANCE = 1e-3  # what refinement may move the channels it does not repair


def _parts(refine: RefineConfig | None = None):
    refine = refine or RefineConfig(steps=20)
    return (
        ProximalRefiner(refine, SANITY),
        SanityChecker(SANITY),
        MusicalityScorer(SETTINGS.musicality),
    )


def refined(
    candidate: Candidate,
    parts: tuple[ProximalRefiner, SanityChecker, MusicalityScorer],
    margin: float,
    scale: np.ndarray | None = None,
) -> RefinementOutcome:
    """One refinement of ``candidate``, re-assessed and kept or not (score margin ``margin``)."""
    refiner, checker, scorer = parts
    config = RefineConfig(score_margin=margin)
    assessor = Assessor(checker, scorer, refiner, fps=FPS, config=config, bas_sigma=0.1,
                        scale=scale)  # fmt: skip
    return assessor.refine(candidate, condition())


def _candidate(motion: np.ndarray, checker: SanityChecker, scorer: MusicalityScorer) -> Candidate:
    report = checker.check_batch(motion[None], FPS, TEMPO)[0]
    score = scorer.score_batch(motion[None], FPS, condition())[0] if report.passed else None
    bas = beat_alignment(motion, FPS, condition(), 0.1)
    return Candidate(0, 7, motion, report, score, bas)


def test_derivative_operator_is_the_banded_stencil_of_the_contract() -> None:
    op = derivative_operator(6, 30.0).toarray()
    expected = np.zeros((6, 6))
    expected[0, :2] = [-30.0, 30.0]
    expected[-1, -2:] = [-30.0, 30.0]
    for t in range(1, 5):
        expected[t, t - 1], expected[t, t + 1] = -15.0, 15.0
    np.testing.assert_array_equal(op, expected)
    assert derivative_operator(6, 30.0).nnz == 2 * 6  # stored sparse: only the stencil
    x = np.random.default_rng(2).normal(size=(6, 3))
    np.testing.assert_allclose(op @ x, time_derivative(x, 30.0), rtol=0, atol=1e-12)


def test_projection_is_idempotent_and_satisfies_the_contract() -> None:
    refiner = ProximalRefiner(RefineConfig(), SANITY)
    rng = np.random.default_rng(1)
    x = torch.as_tensor(rng.normal(size=(40, 25)))
    once = refiner.project(x, FPS)
    np.testing.assert_allclose(refiner.project(once, FPS).numpy(), once.numpy(), atol=1e-12)
    quat = once[:, MotionDim.QUATERNION]
    np.testing.assert_allclose(torch.linalg.vector_norm(quat, dim=1).numpy(), 1.0, atol=1e-12)
    assert (torch.sum(quat[1:] * quat[:-1], dim=1) >= 0).all()
    phase = once[:, MotionDim.PHASE]
    assert ((phase >= 0) & (phase < 1)).all()
    vel = time_derivative(once[:, MotionDim.POSITION], FPS)
    np.testing.assert_allclose(once[:, MotionDim.VELOCITY].numpy(), vel.numpy(), atol=1e-12)
    violations = {k: float(v) for k, v in refiner.violations(once, FPS).items()}
    for name in ("quat_norm", "quat_sign", "velocity", "acceleration", "phase_backward"):
        assert violations[name] == pytest.approx(0.0, abs=1e-20), name


def scaled_distance(a: np.ndarray, b: np.ndarray, scale: np.ndarray) -> float:
    return float(np.sqrt(np.mean(((a.astype(np.float64) - b) / scale) ** 2)))


def test_velocity_incoherent_candidate_is_repaired_within_the_stated_distance() -> None:
    """Stated distance: in the refinement's metric (channels over their std) the repaired motion
    is no farther from the sample than the ground truth is (both are coherent; refinement finds
    the nearest), and the channels it does not repair move by less than 1e-3."""
    parts = _parts()
    _, checker, scorer = parts
    good = good_motion()
    bad = good.copy()
    bad[:, MotionDim.VELOCITY] *= 1.5  # stated velocity no longer the derivative of position
    candidate = _candidate(bad, checker, scorer)
    assert "velocity_coherence" in candidate.sanity.failed
    outcome = refined(candidate, parts, 0.02)
    record = outcome.record
    assert record.accepted, record.reason
    assert outcome.candidate.sanity.passed and record.passed_after and not record.passed_before
    scale = channel_scale(bad, None)
    moved = scaled_distance(outcome.candidate.motion, bad, scale)
    assert 0 < moved <= scaled_distance(good, bad, scale) * (1 + 1e-6)
    for group in ("quaternion", "phase", "momentum", "tension", "angular_velocity"):
        assert record.max_change[group] <= STATED_DISTANCE, (group, record.max_change[group])
    assert record.violations_after["velocity"] < 1e-6 < record.violations_before["velocity"]


def test_coherent_projection_is_the_nearest_coherent_motion() -> None:
    """Weighted least squares: the residual is orthogonal to every coherent direction, so no
    coherent motion (here: the sample's position with its own derivatives, and the ground
    truth) is closer to the sample."""
    rng = np.random.default_rng(3)
    bad = good_motion().astype(np.float64)
    bad[:, :9] += rng.normal(0, 0.05, (len(bad), 9))
    scale = channel_scale(bad, None)
    groups = (MotionDim.POSITION, MotionDim.VELOCITY, MotionDim.ACCELERATION)
    proj = CoherentPath(len(bad), FPS, [scale[g] for g in groups])
    p, v, a = proj(bad[:, 0:3], bad[:, 3:6], bad[:, 6:9])
    np.testing.assert_allclose(v, time_derivative(p, FPS), atol=1e-9)
    np.testing.assert_allclose(a, time_derivative(v, FPS), atol=1e-9)

    def dist(pp: np.ndarray) -> float:
        vv = time_derivative(pp, FPS)
        terms = [(pp - bad[:, 0:3]) / scale[0:3], (vv - bad[:, 3:6]) / scale[3:6],
                 (time_derivative(vv, FPS) - bad[:, 6:9]) / scale[6:9]]  # fmt: skip
        return float(sum(np.sum(t**2) for t in terms))

    best = dist(p)
    for other in (bad[:, 0:3], good_motion()[:, 0:3].astype(np.float64), p + 1e-3):
        assert best <= dist(other)


def test_jerky_candidate_is_smoothed_below_the_jerk_threshold() -> None:
    parts = _parts(RefineConfig(steps=50))
    _, checker, scorer = parts
    jerky = good_motion().astype(np.float64)
    jerky[:, MotionDim.POSITION] += np.random.default_rng(2).normal(0, 0.02, (len(jerky), 3))
    jerky[:, MotionDim.VELOCITY] = time_derivative(jerky[:, MotionDim.POSITION], FPS)
    jerky[:, MotionDim.ACCELERATION] = time_derivative(jerky[:, MotionDim.VELOCITY], FPS)
    candidate = _candidate(jerky.astype(np.float32), checker, scorer)
    assert {"jerk_max", "jerk_percentile"} <= set(candidate.sanity.failed)
    outcome = refined(candidate, parts, 1.0)
    assert outcome.record.passed_after, outcome.candidate.sanity.summary()
    assert outcome.record.max_change["position"] < 0.1  # the noise is 0.02; the path stays put


GRADIENT_STAGE = """
import json, sys
import numpy as np
from inference_fixtures import FPS, SANITY, TEMPO, good_motion
from cc_motiongen.config import RefineConfig
from cc_motiongen.inference.proximal import ProximalRefiner
from cc_motiongen.types import MotionDim
from cc_motiongen.contract import time_derivative

jerky = good_motion().astype(np.float64)
jerky[:, MotionDim.POSITION] += np.random.default_rng(2).normal(0, 0.02, (len(jerky), 3))
jerky[:, MotionDim.VELOCITY] = time_derivative(jerky[:, MotionDim.POSITION], FPS)
jerky[:, MotionDim.ACCELERATION] = time_derivative(jerky[:, MotionDim.VELOCITY], FPS)
refiner = ProximalRefiner(RefineConfig(smooth=False, steps=50), SANITY)  # the gradient alone
out = refiner.refine(jerky.astype(np.float32), FPS, None, TEMPO)
print(json.dumps({"before": refiner.violation_values(jerky, FPS)["jerk"],
                  "after": refiner.violation_values(out, FPS)["jerk"],
                  "dynamo": "torch._dynamo" in sys.modules}))
"""


def test_the_gradient_stage_removes_jerk_without_importing_torch_dynamo() -> None:
    """L-BFGS alone (no smoothing stage) takes the jerk hinge down, in a fresh process that
    never imports ``torch._dynamo`` (constructing a torch optimizer would: ~1.4 s per run)."""
    paths = [str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in paths if p)}
    done = subprocess.run([sys.executable, "-c", GRADIENT_STAGE], env=env, capture_output=True,
                          text=True, timeout=300, check=True)  # fmt: skip
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert found["before"] > 0 and found["after"] < 0.01 * found["before"], found
    assert not found["dynamo"]


def test_jumpy_orientation_with_smooth_position_is_repaired() -> None:
    """What a better-trained model leaves: a path smooth enough for the jerk bound but
    orientation noise beyond the rotation-step bound; smoothing is sized for both."""
    parts = _parts(RefineConfig(steps=50))
    _, checker, scorer = parts
    jumpy = good_motion().astype(np.float64)
    quat = jumpy[:, MotionDim.QUATERNION] + np.random.default_rng(3).normal(0, 0.25, (120, 4))
    jumpy[:, MotionDim.QUATERNION] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    candidate = _candidate(jumpy.astype(np.float32), checker, scorer)
    assert set(candidate.sanity.failed) == {"quaternion_continuity"}, candidate.sanity.failed
    outcome = refined(candidate, parts, 1.0)
    assert outcome.record.passed_after, outcome.candidate.sanity.summary()


def test_backward_phase_is_made_monotone() -> None:
    refiner, checker, _ = _parts()
    motion = good_motion()
    motion[35:39, MotionDim.PHASE] -= 0.2  # a short backward jump, not a wrap
    assert "phase_monotonic" in checker.check_batch(motion[None], FPS, TEMPO)[0].failed
    refined = refiner.refine(motion, FPS)
    assert checker.check_batch(refined[None], FPS, TEMPO)[0].passed
    assert max_change(motion, refined)["phase"] <= 0.2 + 1e-6


def test_refine_rejects_bad_shapes_and_leaves_input_untouched() -> None:
    refiner = ProximalRefiner(RefineConfig(steps=3), SanityConfig())
    with pytest.raises(ValueError, match="refinement needs motion"):
        refiner.refine(np.zeros((10, 24), np.float32), FPS)
    motion = good_motion()
    before = motion.copy()
    refiner.refine(motion, FPS)
    np.testing.assert_array_equal(motion, before)
