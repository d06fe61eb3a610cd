"""Structure-aware loss terms: zero on built-in ground truth, positive on corrupted copies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from cc_motiongen.config import AudioConfig, MotionConfig
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.training.losses import (
    TERMS,
    StructureWeights,
    structure_loss,
    structure_terms,
)
from cc_motiongen.types import MotionDim

FPS = MotionConfig().fps
ZERO_TOL = 1e-8


@pytest.fixture(scope="module")
def ground_truth(tmp_path_factory: pytest.TempPathFactory) -> torch.Tensor:
    """The longest phrase of the built-in corpus at its native rate: (1, 25, F) float64."""
    root = tmp_path_factory.mktemp("builtin")
    synth_corpus(root, AudioConfig(), MotionConfig(), tracks=1, duration=5.0, progress=False)
    arrays = [np.load(p, allow_pickle=False) for p in sorted(Path(root).glob("*/*.motion.npy"))]
    motion = max(arrays, key=len)  # phrases differ in length: whole phrases, never cropped
    assert motion.shape[0] >= 64
    return torch.from_numpy(motion.T[None].astype(np.float64))


def test_every_term_is_zero_on_builtin_ground_truth(ground_truth: torch.Tensor) -> None:
    terms = structure_terms(ground_truth, FPS)
    assert set(terms) == set(TERMS)
    for name, value in terms.items():
        assert float(value) < ZERO_TOL, name


def _corrupt(motion: torch.Tensor, name: str) -> torch.Tensor:
    bad = motion.clone()
    gen = torch.Generator().manual_seed(0)
    if name == "velocity":
        vel = bad[:, MotionDim.VELOCITY]
        bad[:, MotionDim.VELOCITY] = vel + 0.2 * torch.randn(vel.shape, generator=gen).double()
    elif name == "acceleration":
        bad[:, MotionDim.ACCELERATION] *= 1.5
    elif name == "quat_norm":
        bad[:, MotionDim.QUATERNION] *= 1.1
    else:
        bad[:, MotionDim.PHASE] += 0.5
    return bad


@pytest.mark.parametrize("name", list(TERMS))
def test_each_term_is_positive_on_its_corrupted_copy(ground_truth: torch.Tensor, name: str) -> None:
    terms = structure_terms(_corrupt(ground_truth, name), FPS)
    assert float(terms[name]) > 1e-4
    untouched = {"quat_norm", "phase_range"} - {name}
    for other in untouched:  # the orientation and phase terms only see their own channels
        assert float(terms[other]) < ZERO_TOL, other


def _normalizer(motion: torch.Tensor) -> Normalizer:
    flat = motion.transpose(1, 2).reshape(-1, MotionDim.CHANNELS).numpy()
    std = np.where(flat.std(axis=0) > 1e-6, flat.std(axis=0), 1.0)
    return Normalizer(flat.mean(axis=0), std, np.zeros(163), np.ones(163))


def test_structure_loss_denormalises_the_x0_estimate(ground_truth: torch.Tensor) -> None:
    normalizer = _normalizer(ground_truth)
    weights = StructureWeights(velocity=1.0, acceleration=1.0, quat_norm=1.0, phase_range=1.0)
    clean = normalizer.normalize_motion(ground_truth.float())
    loss = structure_loss(clean, normalizer, torch.full((clean.shape[0],), FPS), weights)
    assert set(loss.terms) == set(TERMS)
    assert float(loss.total) < 1e-6  # float32 round trip through the normaliser
    bad = normalizer.normalize_motion(_corrupt(ground_truth, "velocity").float())
    bad.requires_grad_(True)
    worse = structure_loss(bad, normalizer, FPS, weights)
    assert float(worse.total.detach()) > 1e-3
    worse.total.backward()
    assert bad.grad is not None and float(bad.grad[:, MotionDim.VELOCITY].abs().sum()) > 0


def test_disabled_terms_are_not_computed(ground_truth: torch.Tensor) -> None:
    normalizer = _normalizer(ground_truth)
    x = normalizer.normalize_motion(_corrupt(ground_truth, "phase_range").float())
    off = structure_loss(x, normalizer, FPS, StructureWeights())
    assert off.terms == {} and float(off.total) == 0.0
    only_phase = structure_loss(x, normalizer, FPS, StructureWeights(phase_range=2.0))
    assert set(only_phase.terms) == {"phase_range"}
    assert float(only_phase.total) == pytest.approx(2.0 * float(only_phase.terms["phase_range"]))
