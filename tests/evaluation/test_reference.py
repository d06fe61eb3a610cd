"""The reference ground truth for music without motion: shipped CMU phrases plus the built-in
corpus at a fixed seed, at the model's frame rate."""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.config import load_settings
from cc_motiongen.evaluation.reference import REFERENCE_TRACKS, build_reference, mocap_reference
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.sanity import SanityChecker


def test_the_shipped_mocap_reference_is_ground_truth_that_passes_the_checks() -> None:
    motions, fps = mocap_reference()
    assert fps == 30.0 and len(motions) >= 3
    checker = SanityChecker(load_settings().sanity)
    for m in motions:
        assert m.ndim == 2 and m.shape[1] == MotionDim.CHANNELS and np.isfinite(m).all()
        assert checker.check_batch(m[None], fps)[0].passed


@pytest.mark.slow
def test_a_model_at_another_frame_rate_gets_the_reference_at_its_rate(tmp_path) -> None:
    settings = load_settings(motion={"fps": 60.0})
    ref = build_reference(tmp_path / "ref", settings)
    mocap, _ = mocap_reference()
    assert ref.fps == 60.0 and f"{REFERENCE_TRACKS} tracks" in ref.description
    resampled = ref.motions[-len(mocap) :]
    for m30, m60 in zip(mocap, resampled, strict=True):
        assert m60.shape[0] == round(len(m30) * 2)
        np.testing.assert_allclose(m60[::2, MotionDim.POSITION], m30[:, MotionDim.POSITION],
                                   atol=1e-4)  # fmt: skip
