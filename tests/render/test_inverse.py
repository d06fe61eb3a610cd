"""Proof of inverse where the latent decides: ``encode(decode(z))`` gives back z's horizontal
root path and heading (after the encoder's filter); the other channels are reported."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cc_motiongen.contract import angular_velocity
from cc_motiongen.data.bvh import parse_bvh_text
from cc_motiongen.render.bvh_out import bvh_text
from cc_motiongen.render.inverse import inverse_report
from cc_motiongen.types import MotionDim


def test_cmu_ground_truth_comes_back_through_the_encoder(cmu_latent, cmu_decoded) -> None:
    report = inverse_report(cmu_latent, cmu_decoded)
    assert report.frames == cmu_latent.shape[0]
    assert report.position_mm < 2.0
    assert report.yaw_deg < 0.5
    assert report.velocity_mm_s < 2.0 * 30
    # tension is matched, not solved for: a dancer's body of another take (this one is left
    # out of the database) is within a quarter of it on most frames
    assert report.relative["tension"][0] <= 0.25
    for name in ("momentum", "stability"):
        assert all(np.isfinite(report.relative[name])), name
    assert report.bone_length_change_m < 1e-9
    assert report.lowest_foot_m > -0.005


def test_bvh_carries_the_latent_root_exactly(cmu_latent, cmu_decoded) -> None:
    take = parse_bvh_text(bvh_text(cmu_decoded))
    assert take.frames.shape[0] == cmu_latent.shape[0]
    assert take.fps == pytest.approx(30.0, abs=1e-9)
    root = take.frames[:, [0, 2]]
    want = cmu_latent[:, [0, 2]] - cmu_latent[0, [0, 2]]
    np.testing.assert_allclose(root - root[0], want, atol=2e-6)
    # the root joint carries the latent's whole orientation, so its angular velocity too
    omega = angular_velocity(cmu_decoded.root_quaternion, 30.0)
    np.testing.assert_allclose(omega, cmu_latent[:, MotionDim.ANGULAR_VELOCITY], atol=1e-3)


LOOP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "loops" / "loop_garzul.flac"


@pytest.fixture(scope="module")
def generated() -> np.ndarray:
    """A motion the bundled model returns for a real loop (contract projection on)."""
    if not LOOP.is_file():
        pytest.skip(f"the loops are not at {LOOP.parent}")
    from cc_motiongen.checkpoint.exported import load_model
    from cc_motiongen.config import load_settings
    from cc_motiongen.data.condition import song_condition
    from cc_motiongen.data.features import analyze_audio
    from cc_motiongen.inference.generation import frames_for, resolve_model, sampling_with
    from cc_motiongen.inference.sampler import SpeculativeSampler

    settings = load_settings()
    sampler = SpeculativeSampler.from_model(load_model(resolve_model(None)), settings)
    analysis = analyze_audio(LOOP, settings.audio, progress=False)
    condition = song_condition(analysis, (0.0, analysis.duration))
    sampling = sampling_with(settings.sampling, num_candidates=4, steps=10, seed=0)
    frames = frames_for(analysis.duration, sampler.fps)
    return sampler.generate(condition, frames, sampling).best.motion


@pytest.mark.slow
def test_a_generated_motion_comes_back_through_the_encoder(generated) -> None:
    """The horizontal root path, the heading, the bones and the floor meet their tolerances on
    what the model returns too. Tension, momentum and stability are measured here but not
    asserted: they choose the capture, they are not solved for (docs/render.md gives them)."""
    from cc_motiongen.render.decode import decode_motion

    report = inverse_report(generated, decode_motion(generated, 30.0))
    assert report.frames == generated.shape[0]
    assert report.position_mm < 2.0
    assert report.yaw_deg < 0.5
    assert report.velocity_mm_s < 2.0 * 30
    assert report.bone_length_change_m < 1e-9
    assert report.lowest_foot_m > -0.005
    for name in ("tension", "momentum", "stability"):
        assert all(np.isfinite(report.relative[name])), name
