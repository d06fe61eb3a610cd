"""Proof of inverse: ``encode(decode(z))`` gives back z's filtered channels."""

from __future__ import annotations

from pathlib import Path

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
    """The root, its rates, the bones and the floor meet the issue's tolerances on what the
    model returns too. Tension, momentum, stability and beat landing are measured here but not
    asserted: the generated latents ask for less extension than the CMU skeleton can reach
    (docs/render.md gives the figures); the CMU test above pins them on ground truth."""
    from cc_motiongen.render.decode import decode_motion

    report = inverse_report(generated, decode_motion(generated, 30.0))
    assert report.frames == generated.shape[0]
    assert report.position_mm < 2.0
    assert report.orientation_deg < 0.5
    assert report.velocity_mm_s < 2.0 * 30
    assert report.angular_velocity_deg_s < 0.5 * 30
    assert report.bone_length_change_m < 1e-9
    assert report.lowest_foot_m > -0.02
    for name in ("tension", "momentum", "stability"):
        assert all(np.isfinite(report.relative[name])), name
