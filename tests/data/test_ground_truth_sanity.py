"""The sanity checker accepts all ground truth: the built-in corpus and encoded CMU mocap.

The checker's thresholds are calibrated so that real and built-in motion passes;
these tests hold them to it with the checker's own defaults and each phrase's tempo.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from inputs_data import read_track

from cc_motiongen.config import AudioConfig, MotionConfig, SanityConfig
from cc_motiongen.data.bvh import parse_bvh
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.data.mocap import encode_take
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.types import MotionTrajectory
from cc_motiongen.validation.sanity import SanityChecker
from real_data import shared_data

DEFAULT_CORPUS_TRACKS = 16  # the first tracks of `cc-motiongen synth-data` (seed 0, 30 s)


def failures(checker: SanityChecker, motion: np.ndarray, fps: float, tempo: float) -> list[str]:
    report = checker.check(MotionTrajectory(motion, fps), tempo)
    return [] if report.passed else [report.summary()]


@pytest.fixture(scope="module")
def checker() -> SanityChecker:
    return SanityChecker(SanityConfig())


def test_every_default_corpus_phrase_passes(tmp_path_factory, checker: SanityChecker) -> None:
    root: Path = tmp_path_factory.mktemp("default-corpus")
    synth_corpus(root, AudioConfig(), MotionConfig(), tracks=DEFAULT_CORPUS_TRACKS, progress=False)
    motions, tempi, names = [], [], []
    for folder in sorted(root.iterdir()):
        for p in read_track(folder):
            motions.append(p.motion)
            tempi.append(p.entry["tempo"])
            names.append(f"{p.track}/{p.entry['phrase_id']}")
    bad = [
        (name, failure)
        for motion, tempo, name in zip(motions, tempi, names, strict=True)
        for failure in failures(checker, motion, 30.0, tempo)
    ]
    assert len(names) >= 3 * DEFAULT_CORPUS_TRACKS
    assert not bad, bad


def test_every_session_corpus_phrase_passes(corpus, checker: SanityChecker) -> None:
    bad = [
        (p.track, p.entry["phrase_id"], failure)
        for phrases in corpus.values()
        for p in phrases
        for failure in failures(checker, p.motion, p.meta["motion_fps"], p.entry["tempo"])
    ]
    assert not bad, bad


def test_every_encoded_cmu_phrase_passes(mocap_files, checker: SanityChecker) -> None:
    audio = AudioConfig()
    song = analyze_audio(shared_data("music") / "Kevin_MacLeod_-_Vibe_Ace.ogg", audio)
    bad, count = [], 0
    for path in mocap_files:
        take = parse_bvh(path)
        for fps in (30.0, 60.0):
            for paired in (None, song):
                for e in encode_take(take, fps=fps, audio=audio, song=paired, offset=2.0):
                    count += 1
                    for failure in failures(checker, e.motion, fps, e.span.tempo):
                        bad.append((path.name, fps, paired is not None, e.span.index, failure))
    assert count >= 4 * len(mocap_files)
    assert not bad, bad
