"""The in-loop contract projection does nothing to ground truth beyond float rounding.

Built-in corpus phrases and CMU takes encoded by data/mocap.py (alone and re-timed to real
music) already obey the latent contract; projecting them (model/projection.py) with the bundled
model's statistics and each phrase's tempo must give them back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import cc_motiongen
from cc_motiongen.config import AudioConfig, SanityConfig
from cc_motiongen.data.bvh import parse_bvh
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.data.mocap import encode_take
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.model.projection import ContractProjection
from cc_motiongen.types import MotionDim
from real_data import shared_data

ROUNDING = 2e-3  # of each channel's std: float32 latents, derivatives amplify their rounding


@pytest.fixture(scope="module")
def projection() -> ContractProjection:
    path = Path(cc_motiongen.__file__).parent / "assets" / "model" / "normalizer.json"
    norm = Normalizer.load(path)
    return ContractProjection(SanityConfig(), norm.motion_mean, norm.motion_std)


def change(projection: ContractProjection, motion: np.ndarray, fps: float, tempo: float) -> float:
    """Largest change of the projection, in units of each channel's std (phase circular)."""
    x = torch.as_tensor(np.asarray(motion, np.float64).T[None].copy())
    out = projection.physical(x, fps, tempo)[0].numpy().T
    diff = np.abs(out - motion)
    phase = diff[:, MotionDim.PHASE]
    diff[:, MotionDim.PHASE] = np.minimum(phase, 1.0 - phase)
    return float((diff / projection.scale).max())


def test_projection_leaves_the_builtin_corpus_unchanged(corpus, projection) -> None:
    changes = [
        (p.track, p.entry["phrase_id"], change(projection, p.motion, 30.0, p.entry["tempo"]))
        for phrases in corpus.values()
        for p in phrases
    ]
    assert len(changes) >= 8
    assert max(c[2] for c in changes) <= ROUNDING, max(changes, key=lambda c: c[2])


def test_projection_leaves_encoded_cmu_takes_unchanged(mocap_files, projection) -> None:
    audio = AudioConfig()
    song = analyze_audio(shared_data("music") / "Kevin_MacLeod_-_Vibe_Ace.ogg", audio)
    changes = []
    for path in mocap_files:
        take = parse_bvh(path)
        for fps in (30.0, 60.0):
            for paired in (None, song):
                for e in encode_take(take, fps=fps, audio=audio, song=paired, offset=2.0):
                    changes.append(
                        (path.name, fps, change(projection, e.motion, fps, e.span.tempo))
                    )
    assert len(changes) >= 4 * len(mocap_files)
    assert max(c[2] for c in changes) <= ROUNDING, max(changes, key=lambda c: c[2])
