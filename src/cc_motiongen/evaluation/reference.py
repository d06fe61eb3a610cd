"""The reference ground truth that generated motion is compared with where the music has none.

Real music comes without motion, so its Fréchet distances are taken against a fixed reference
set, built reproducibly: the built-in corpus at :data:`REFERENCE_SEED` (:data:`REFERENCE_TRACKS`
tracks, a seed neither the bundled model's corpus nor the held-out evaluation tracks use) plus the
encoded CMU takes shipped with the package (``assets/reference/cmu-131.npz``, built by
``scripts/build_reference.py``). ``evaluation.json`` states this in ``reference``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cc_motiongen.config import Settings
from cc_motiongen.data.augment import resample_motion
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.errors import DataError
from cc_motiongen.evaluation.sets import held_out_corpus

REFERENCE_SEED = 7919
REFERENCE_TRACKS = 8
MOCAP_REFERENCE = Path(__file__).resolve().parents[1] / "assets" / "reference" / "cmu-131.npz"


@dataclass(frozen=True)
class Reference:
    """Ground-truth motions ``(F_i, 25)`` at ``fps`` and what they are."""

    motions: tuple[np.ndarray, ...]
    fps: float
    description: str


def mocap_reference(path: Path = MOCAP_REFERENCE) -> tuple[list[np.ndarray], float]:
    """The encoded CMU phrases shipped with the package and their frame rate."""
    if not path.is_file():
        raise DataError("the reference motion set is missing from the package", file=path)
    with np.load(path, allow_pickle=False) as archive:
        fps = float(archive["fps"])
        motions = [archive[name] for name in sorted(archive.files) if name != "fps"]
    return motions, fps


def mocap_at(fps: float) -> list[np.ndarray]:
    """The shipped CMU phrases at ``fps`` (resampled when it is not theirs)."""
    mocap, mocap_fps = mocap_reference()
    if abs(mocap_fps - fps) > 1e-6:  # a model at another frame rate: the same takes, resampled
        mocap = [
            resample_motion(m, mocap_fps, np.arange(round(len(m) * fps / mocap_fps)) / fps)
            for m in mocap
        ]
    return mocap


def build_reference(folder: Path, settings: Settings) -> Reference:
    """The reference set: the built-in corpus at the reference seed (written under ``folder``
    once) and the shipped CMU phrases (30 fps, resampled to ``motion.fps`` when it differs)."""
    corpus = held_out_corpus(folder, settings, REFERENCE_TRACKS, REFERENCE_SEED)
    loader = PhraseLoader(str(corpus), settings.audio, settings.data, settings.motion)
    motions = [m for i in range(len(loader)) if (m := loader.load(i).motion) is not None]
    mocap = mocap_at(settings.motion.fps)
    description = (
        f"built-in corpus, {REFERENCE_TRACKS} tracks at seed {REFERENCE_SEED} "
        f"({len(motions)} phrases), plus {len(mocap)} phrases of encoded CMU motion capture "
        f"(subject 131, shipped in the package)"
    )
    return Reference(tuple([*motions, *mocap]), settings.motion.fps, description)
