"""Fixtures of the evaluation tests: the bundled model and a small held-out built-in corpus."""

from __future__ import annotations

from pathlib import Path

import pytest

from cc_motiongen.checkpoint.exported import LoadedModel, load_model
from cc_motiongen.config import Settings, load_settings
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.inference.generation import resolve_model


@pytest.fixture(scope="session")
def settings() -> Settings:
    return load_settings()


@pytest.fixture(scope="session")
def bundled() -> LoadedModel:
    return load_model(resolve_model(None))


@pytest.fixture(scope="session")
def corpus(tmp_path_factory: pytest.TempPathFactory, settings: Settings) -> Path:
    """Two short built-in tracks at a seed the bundled model never saw."""
    root = tmp_path_factory.mktemp("eval-corpus")
    synth_corpus(
        root, settings.audio, settings.motion, tracks=2, seed=4242, duration=12.0, progress=False
    )
    return root
