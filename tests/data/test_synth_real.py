"""``synth-data --audio``: the built-in dancer on real music, and CMU takes re-timed to it.

A real clip goes in; its phrases come out in the on-disk format beside synthesised tracks, with
ground truth that passes every sanity check and the tempo and beats the front end tracked.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from inputs_data import read_track, tiled_loop, write_wav

from cc_motiongen.config import AudioConfig, MotionConfig, SanityConfig
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.data.synth_real import synth_real_corpus
from cc_motiongen.errors import ConfigError, DataError
from cc_motiongen.types import MotionTrajectory
from cc_motiongen.validation.sanity import SanityChecker
from real_data import shared_data

AUDIO = AudioConfig()
CLIP_S = 12.0
CLI = (sys.executable, "-m", "cc_motiongen")
TRACKS = ("--tracks", "1", "--duration", "8")  # one synthesised track beside the real one


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("clip")
    y, _ = tiled_loop(shared_data("loops") / "loop_garzul.flac", AUDIO.sample_rate, CLIP_S)
    return write_wav(folder / "garzul.wav", y, AUDIO.sample_rate)


def failures(track: Path) -> list[str]:
    checker = SanityChecker(SanityConfig())
    bad = []
    for p in read_track(track):
        traj = MotionTrajectory(p.motion, p.meta["motion_fps"])
        report = checker.check(traj, p.entry["tempo"])
        bad += [] if report.passed else [f"{track.name}/{p.entry['phrase_id']}: {report.summary()}"]
    return bad


def test_synth_data_audio_on_a_real_clip(clip: Path, tmp_path: Path) -> None:
    done = subprocess.run(
        [*CLI, "synth-data", "--out", str(tmp_path), "--audio", str(clip), *TRACKS],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "wrote 1 tracks on real music" in done.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real-garzul", "synth-0000"]
    phrases = read_track(tmp_path / "real-garzul")
    song = analyze_audio(clip, AUDIO, progress=False)
    assert phrases[0].meta["tempo"] == pytest.approx(song.tempo)
    assert len(phrases) == len(song.phrases) >= 2
    for phrase, span in zip(phrases, song.phrases, strict=True):
        assert phrase.entry["tempo"] == pytest.approx(span.tempo)
        np.testing.assert_allclose(phrase.beats, span.beat_times, atol=1e-6)
        assert phrase.motion.shape == (round((span.end_time - span.start_time) * 30.0), 25)
    assert failures(tmp_path / "real-garzul") == []
    assert failures(tmp_path / "synth-0000") == []


def test_mocap_takes_retimed_to_real_music_pass_every_check(clip: Path, tmp_path: Path) -> None:
    corpus = synth_real_corpus(
        clip, tmp_path, AUDIO, MotionConfig(), mocap=shared_data("mocap"), progress=False
    )
    names = [f.name for f in corpus.folders]
    assert names[0] == "real-garzul" and any(n.startswith("mocap-131_01") for n in names)
    song = analyze_audio(clip, AUDIO, progress=False)
    for folder in corpus.folders:
        assert failures(folder) == []
        assert read_track(folder)[0].meta["tempo"] == pytest.approx(song.tempo)


def test_sources_without_audio_are_refused(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no audio files"):
        synth_real_corpus(tmp_path, tmp_path / "out", AUDIO, MotionConfig(), progress=False)
    with pytest.raises(DataError, match="not found"):
        synth_real_corpus(tmp_path / "nope", tmp_path, AUDIO, MotionConfig(), progress=False)


def test_capture_retimed_to_a_loops_beats_is_on_the_beat(clip: Path) -> None:
    """Each CMU take played through the beat warp: its speed dips land on the loop's beats, at
    least 0.1 above the chance level and above the take at its own timing; the knots are beats
    and no stretch leaves the bounds (so the take's jerk stays a capture's)."""
    from cc_motiongen.data.bvh import parse_bvh
    from cc_motiongen.data.mocap import kinematic_beats, take_signals
    from cc_motiongen.data.retime import STRETCH, beat_warp
    from cc_motiongen.validation.body_beats import body_beats

    song = analyze_audio(clip, AUDIO, progress=False)
    for path in sorted(shared_data("mocap").glob("*.bvh")):
        take = parse_bvh(path)
        own = take_signals(take, 30.0)
        warp = beat_warp(kinematic_beats(own), song.beat_times)
        assert np.isin(warp.output, song.beat_times).all()
        stretch = np.diff(warp.take) / np.diff(warp.output)
        assert STRETCH[0] <= stretch.min() and stretch.max() <= STRETCH[1]
        retimed = take_signals(take, 30.0, warp=warp)
        before = body_beats(own.joints, 30.0, song.beat_times)
        after = body_beats(retimed.joints, 30.0, song.beat_times)
        assert after.music_to_motion >= after.chance + 0.1, (path.name, after)
        assert after.music_to_motion > before.music_to_motion + 0.05, (path.name, before, after)


def test_couplings_write_several_dancers_on_one_file(clip: Path, tmp_path: Path) -> None:
    """``--couplings 3``: three tracks on the same music and beats, each a different dancer
    (its own seed), every one passing the checks; the first is the one-coupling track."""
    one = synth_real_corpus(clip, tmp_path / "one", AUDIO, MotionConfig(), progress=False)
    three = synth_real_corpus(
        clip, tmp_path / "three", AUDIO, MotionConfig(), couplings=3, progress=False
    )
    assert [f.name for f in three.folders] == ["real-garzul", "real-garzul-2", "real-garzul-3"]
    first = read_track(one.folders[0])[0].motion
    motions = [read_track(f)[0].motion for f in three.folders]
    np.testing.assert_array_equal(motions[0], first)
    assert not np.allclose(motions[1], motions[0]) and not np.allclose(motions[2], motions[1])
    beats = [read_track(f)[0].beats for f in three.folders]
    np.testing.assert_array_equal(beats[1], beats[0])
    assert all(failures(f) == [] for f in three.folders)
    with pytest.raises(ConfigError, match="at least one coupled dancer"):
        synth_real_corpus(clip, tmp_path / "none", AUDIO, MotionConfig(), couplings=0)
