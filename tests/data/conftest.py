"""Fixtures of the real-inputs tests: a small built-in corpus and the real mocap takes."""

from __future__ import annotations

from pathlib import Path

import pytest
from inputs_data import Phrase, read_track

from cc_motiongen.config import AudioConfig, MotionConfig
from real_data import shared_data

CORPUS_TRACKS = 8
CORPUS_SECONDS = 20.0


@pytest.fixture(scope="session")
def audio_cfg() -> AudioConfig:
    return AudioConfig()


@pytest.fixture(scope="session")
def corpus_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small built-in corpus written once per session."""
    from cc_motiongen.data.synthetic import synth_corpus

    root = tmp_path_factory.mktemp("corpus")
    synth_corpus(
        root,
        AudioConfig(),
        MotionConfig(),
        tracks=CORPUS_TRACKS,
        seed=3,
        duration=CORPUS_SECONDS,
        progress=False,
    )
    return root


@pytest.fixture(scope="session")
def corpus(corpus_root: Path) -> dict[str, list[Phrase]]:
    return {f.name: read_track(f) for f in sorted(corpus_root.iterdir())}


@pytest.fixture(scope="session")
def mocap_files() -> list[Path]:
    files = sorted(shared_data("mocap").glob("*.bvh"))
    if not files:
        pytest.skip("no BVH files in the mocap folder")
    return files
