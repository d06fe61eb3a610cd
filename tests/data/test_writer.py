"""The on-disk writer: what it writes, what it refuses, and that the loader reads it back."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from inputs_data import read_track

from cc_motiongen.config import AudioConfig, DataConfig, MotionConfig
from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import AudioFeatures

FPS = 22050 / 512


def features(frames: int, seed: int = 0) -> AudioFeatures:
    rng = np.random.default_rng(seed)
    return AudioFeatures(
        mel=rng.normal(size=(frames, 128)),
        chroma=rng.random((frames, 12)),
        mfcc=rng.normal(size=(frames, 20)),
        rms=rng.random(frames),
        spectral_centroid=rng.uniform(500, 3000, frames),
        onset_strength=rng.random(frames),
        fps=FPS,
    )


def record(pid: str = "p000", start: float = 0.0, seconds: float = 2.0, **kw) -> PhraseRecord:
    frames = round(seconds * FPS)
    defaults = dict(
        phrase_id=pid,
        start_time=start,
        end_time=start + seconds,
        num_bars=1,
        audio=features(frames),
        motion=np.zeros((round(seconds * 30), 25), np.float32),
        beat_times=np.array([0.0, 0.5, 1.0, 1.5]),
        tempo=120.0,
        section="verse",
    )
    defaults.update(kw)
    return PhraseRecord(**defaults)


def test_round_trip_with_numpy_and_json(tmp_path: Path) -> None:
    phrases = [record("p000"), record("p001", start=2.0, section=None, tempo=None)]
    folder = write_track(
        tmp_path,
        "t1",
        phrases,
        tempo=120.0,
        audio_fps=FPS,
        motion_fps=30.0,
        style="x",
        key="C",
        mode="major",
    )
    assert folder == tmp_path / "t1"
    meta = json.loads((folder / "metadata.json").read_text())
    assert {k: meta[k] for k in ("track_id", "tempo", "style", "key", "mode")} == {
        "track_id": "t1",
        "tempo": 120.0,
        "style": "x",
        "key": "C",
        "mode": "major",
    }
    first, second = meta["phrases"]
    assert first == {
        "phrase_id": "p000",
        "start_time": 0.0,
        "end_time": 2.0,
        "duration": 2.0,
        "num_bars": 1,
        "tempo": 120.0,
        "beat_times": [0.0, 0.5, 1.0, 1.5],
        "section": "verse",
    }
    assert "tempo" not in second and "section" not in second
    back = read_track(folder)
    np.testing.assert_allclose(back[0].audio["mel"], phrases[0].audio.mel.astype(np.float32))
    np.testing.assert_array_equal(back[1].audio["beat_times"], [0.0, 0.5, 1.0, 1.5])
    assert back[0].motion.dtype == np.float32 and back[0].motion.shape == (60, 25)
    assert not list(folder.glob(".tmp-*"))  # temp files were all renamed


def test_the_loader_reads_what_the_writer_wrote(tmp_path: Path) -> None:
    from cc_motiongen.data.loader import PhraseLoader

    write_track(tmp_path, "t1", [record()], tempo=120.0, audio_fps=FPS, motion_fps=30.0)
    loader = PhraseLoader(str(tmp_path), AudioConfig(), DataConfig(), MotionConfig())
    phrase = loader.load(0)
    assert (phrase.track_id, phrase.phrase_id, phrase.tempo) == ("t1", "p000", 120.0)
    assert phrase.audio.stack().shape == (round(2 * FPS), 163)
    np.testing.assert_allclose(phrase.bar_times, [0.0])


@pytest.mark.parametrize("bad", ["../up", "a/b", ".hidden", "x\n", "", "é"])
def test_ids_that_could_leave_the_root_are_refused_before_writing(tmp_path: Path, bad: str) -> None:
    with pytest.raises(DataError, match="invalid id"):
        write_track(tmp_path, bad, [record()])
    with pytest.raises(DataError, match="invalid id"):
        write_track(tmp_path, "ok", [record(bad)])
    assert not any(tmp_path.rglob("*.npz"))


def test_duplicate_phrase_ids_are_refused(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="duplicate phrase_id"):
        write_track(tmp_path, "t1", [record(), record(start=2.0)])


def test_bad_motion_and_beats_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ShapeError, match=r"\(F, 25\)"):
        write_track(tmp_path, "t1", [record(motion=np.zeros((60, 24)))])
    nan = np.zeros((60, 25))
    nan[3, 4] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        write_track(tmp_path, "t1", [record(motion=nan)])
    with pytest.raises(DataError, match="strictly increasing"):
        write_track(tmp_path, "t1", [record(beat_times=np.array([0.0, 0.5, 0.5]))])
    with pytest.raises(DataError, match=r"\[0, duration\]"):
        write_track(tmp_path, "t1", [record(beat_times=np.array([0.0, 2.5]))])
    with pytest.raises(DataError, match="start_time < end_time"):
        write_track(tmp_path, "t1", [replace(record(start=3.0), end_time=2.0)])
    assert not (tmp_path / "t1").exists()


def test_rewriting_without_motion_removes_the_stale_motion_file(tmp_path: Path) -> None:
    folder = write_track(tmp_path, "t1", [record()])
    assert (folder / "p000.motion.npy").exists()
    write_track(tmp_path, "t1", [record(motion=None)])
    assert not (folder / "p000.motion.npy").exists() and (folder / "p000.audio.npz").exists()


def test_a_motion_only_phrase_has_no_audio_archive(tmp_path: Path) -> None:
    folder = write_track(tmp_path, "t1", [record(audio=None)], motion_fps=30.0)
    assert (folder / "p000.motion.npy").exists() and not (folder / "p000.audio.npz").exists()
    with pytest.raises(DataError, match="audio, motion or both"):
        write_track(tmp_path, "t2", [record(audio=None, motion=None)])
