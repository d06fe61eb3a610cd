"""Proof of inverse (issue 18, part 2): ``encode(decode(z))`` gives back z's filtered channels."""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.data.bvh import parse_bvh_text
from cc_motiongen.data.latents import angular_velocity
from cc_motiongen.render.bvh_out import bvh_text
from cc_motiongen.render.inverse import inverse_report
from cc_motiongen.types import MotionDim


def test_cmu_ground_truth_comes_back_through_the_encoder(cmu_latent, cmu_decoded) -> None:
    report = inverse_report(cmu_latent, cmu_decoded)
    assert report.frames == cmu_latent.shape[0]
    assert report.position_mm < 2.0
    assert report.orientation_deg < 0.5
    assert report.velocity_mm_s < 2.0 * 30
    assert report.angular_velocity_deg_s < 0.5 * 30
    for name in ("tension", "momentum", "stability"):
        median, p95 = report.relative[name]
        assert median <= 0.10, (name, median)
        assert p95 <= 0.25, (name, p95)
    assert report.bone_length_change_m < 1e-9
    assert report.lowest_foot_m > -0.02
    assert report.beats_on_wraps >= 0.75
    assert np.isfinite(report.foot_skating_m_s)


def test_bvh_carries_the_latent_root_exactly(cmu_latent, cmu_decoded) -> None:
    take = parse_bvh_text(bvh_text(cmu_decoded))
    assert take.frames.shape[0] == cmu_latent.shape[0]
    assert take.fps == pytest.approx(30.0, abs=1e-9)
    root = take.frames[:, :3]
    want = cmu_latent[:, MotionDim.POSITION] - cmu_latent[0, MotionDim.POSITION]
    np.testing.assert_allclose(root - root[0], want, atol=2e-6)
    omega = angular_velocity(cmu_decoded.root_quaternion, 30.0)
    np.testing.assert_allclose(omega, cmu_latent[:, MotionDim.ANGULAR_VELOCITY], atol=1e-3)
