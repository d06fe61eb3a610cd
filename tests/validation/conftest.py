"""Fixtures of the selection-layer tests: valid latents and matching music (selection_latents)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from cc_motiongen.config import load_settings
from cc_motiongen.types import AudioCondition, PhraseData
from real_data import SHARED_DATA
from selection_latents import Song, build_condition, build_motion


@pytest.fixture
def make_motion() -> Callable[..., np.ndarray]:
    return build_motion


@pytest.fixture
def make_condition() -> Callable[..., AudioCondition]:
    return build_condition


@pytest.fixture
def song() -> Song:
    return Song()


@pytest.fixture(scope="session")
def builtin_corpus(tmp_path_factory: pytest.TempPathFactory) -> list[PhraseData]:
    """Six tracks of the built-in corpus (the first six of the calibration set), loaded."""
    from cc_motiongen.data.loader import PhraseLoader
    from cc_motiongen.data.synthetic import synth_corpus

    settings = load_settings()
    root = tmp_path_factory.mktemp("corpus")
    synth_corpus(root, settings.audio, settings.motion, tracks=6, seed=0, progress=False)
    loader = PhraseLoader(str(root), settings.audio, settings.data, settings.motion)
    return [loader.load(i) for i in range(len(loader))]


@pytest.fixture(scope="session")
def cmu_takes() -> list[object]:
    """The three CMU motion-capture takes of ../shared/data/mocap, parsed."""
    from cc_motiongen.data.mocap import parse_bvh

    folder = SHARED_DATA / "mocap"
    takes = sorted(folder.glob("*.bvh")) if folder.is_dir() else []
    if not takes:
        pytest.skip(f"real motion capture in {folder} is absent")
    return [parse_bvh(path) for path in takes]
