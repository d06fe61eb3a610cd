"""Shared test fixtures: the real data folder, the tiny corpus and the tiny trained model."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from corpus import write_corpus
from real_data import SHARED_DATA, shared_data
from tiny_model import TinyRun, make_tiny_run

__all__ = ["SHARED_DATA", "shared_data"]


# Tests never probe cloud metadata servers and keep BLAS to one thread per process.
os.environ.setdefault("NO_GCE_CHECK", "true")
os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under xdist, compile librosa's numba kernels once in the controller before any worker
    starts. The tests use librosa as the independent reference (the package's audio front end
    is NumPy/SciPy). Numba keeps compiled kernels in an on-disk cache (``__pycache__`` beside
    librosa) that is not safe for processes compiling the same kernel at the same time, which
    in a fresh environment is every worker and every CLI subprocess importing librosa at once;
    after this they only read it. Importing librosa compiles its typed kernels; the calls
    below compile the lazy ones the tests reach."""
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    import librosa
    import numpy as np

    from cc_motiongen.data.synthetic import synth_music

    sr = 22050
    y, _ = synth_music(0, 120.0, 6.0, sr)
    y = np.asarray(y, dtype=np.float32)
    power = np.abs(librosa.stft(y)) ** 2
    mel = librosa.power_to_db(librosa.feature.melspectrogram(S=power, sr=sr))
    librosa.feature.chroma_stft(S=power, sr=sr)
    librosa.feature.mfcc(S=mel, n_mfcc=20)
    librosa.onset.onset_strength(S=mel, sr=sr)
    librosa.onset.onset_detect(y=y, sr=sr)
    librosa.beat.beat_track(y=y, sr=sr)


@pytest.fixture(autouse=True)
def _clean_ccmg_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """No CCMG_* variable from the developer's shell leaks into a test."""
    for name in list(os.environ):
        if name.startswith("CCMG_"):
            monkeypatch.delenv(name, raising=False)


@pytest.fixture(scope="session")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four tracks of three phrases (1.2 s each) in the on-disk format (``tests/corpus.py``)."""
    return write_corpus(tmp_path_factory.mktemp("corpus"))


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> TinyRun:
    """The tiny model trained on two tracks of the built-in corpus (``tests/tiny_model.py``)."""
    return make_tiny_run(tmp_path_factory.mktemp("inference"))
