"""`cc-motiongen score`: real files, real subprocesses, strict JSON, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.sanity import CHECK_NAMES
from real_data import SHARED_DATA
from selection_latents import AUDIO_FPS, Song, build_features, build_motion


def run_score(*args: str | Path) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "cc_motiongen", "score", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def strict_json(text: str) -> dict:
    def refuse(name: str) -> None:
        raise AssertionError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def save(path: Path, motion: np.ndarray) -> Path:
    np.save(path, motion.astype(np.float32))
    return path


@pytest.fixture
def track(tmp_path: Path) -> Path:
    """One track on disk at 24 motion fps, 120 bpm: returns the phrase's audio.npz."""
    song, fps = Song(), 24.0
    record = PhraseRecord(
        phrase_id="p000",
        start_time=0.0,
        end_time=8.0,
        num_bars=4,
        audio=build_features(song, 8.0),
        motion=build_motion(song, frames=192, fps=fps).astype(np.float32),
        beat_times=song.beats(8.0)[:-1],
        tempo=song.tempo,
    )
    folder = write_track(
        tmp_path / "data", "song1", [record], tempo=120.0, audio_fps=AUDIO_FPS, motion_fps=fps
    )
    return folder / "p000.audio.npz"


def test_without_audio_only_sanity_runs(tmp_path):
    proc = run_score(save(tmp_path / "m.npy", build_motion()), "--json")
    assert proc.returncode == 0, proc.stderr
    out = strict_json(proc.stdout)
    assert set(out) == {"sanity", "musicality", "beat_alignment"}
    assert out["sanity"]["passed"] is True
    assert [c["name"] for c in out["sanity"]["checks"]] == list(CHECK_NAMES)
    rate = next(c for c in out["sanity"]["checks"] if c["name"] == "phase_rate")
    assert rate["passed"] is None and rate["value"] is None  # no tempo without music
    assert out["musicality"] is None and out["beat_alignment"] is None


def test_features_give_tempo_beats_and_the_tracks_motion_fps(tmp_path, track):
    motion = build_motion(Song(), frames=192, fps=24.0)
    proc = run_score(save(tmp_path / "m.npy", motion), "--features", track, "--json")
    assert proc.returncode == 0, proc.stderr
    out = strict_json(proc.stdout)
    assert out["sanity"]["passed"] is True
    rate = next(c for c in out["sanity"]["checks"] if c["name"] == "phase_rate")
    assert rate["passed"] is True and rate["value"] < 0.01  # tempo came from the metadata
    music = out["musicality"]
    assert set(music["components"]) == {
        "beat_alignment",
        "onset_alignment",
        "energy_match",
        "phrase_landing",
        "momentum_continuity",
        "tension_arc",
    }
    assert 0.5 < music["total"] <= 1.0 and music["confidence"] == 1.0
    bas = out["beat_alignment"]
    assert bas["fps"] == 24.0 and bas["sigma_s"] == 0.1
    assert bas["music_to_motion"] > 0.7 and bas["motion_to_music"] > 0.7


def test_explicit_fps_overrides_the_track(tmp_path, track):
    proc = run_score(save(tmp_path / "m.npy", build_motion()), "--features", track, "--fps", "30")
    assert proc.returncode == 0, proc.stderr
    assert "30 fps" in proc.stdout


def test_nan_motion_reports_finite_and_skips_the_rest(tmp_path, track):
    motion = build_motion(frames=192, fps=24.0)
    motion[10, 4] = np.nan
    proc = run_score(save(tmp_path / "nan.npy", motion), "--features", track, "--json")
    assert proc.returncode == 0, proc.stderr
    out = strict_json(proc.stdout)
    checks = out["sanity"]["checks"]
    assert out["sanity"]["passed"] is False
    assert checks[0] == {"name": "finite", "passed": False, "value": 1.0, "threshold": 0.0}
    assert all(c["passed"] is None and c["value"] is None for c in checks[1:])
    assert out["musicality"] is None and out["beat_alignment"] is None


def test_failing_motion_still_exits_zero_and_names_the_check(tmp_path):
    motion = build_motion()
    motion[40:50, MotionDim.QUATERNION] *= 1.5
    proc = run_score(save(tmp_path / "bad.npy", motion))
    assert proc.returncode == 0, proc.stderr
    assert "sanity: FAILED" in proc.stdout
    line = next(x for x in proc.stdout.splitlines() if "quaternion_norm" in x)
    assert "FAIL" in line and "0.5" in line


def test_table_lists_checks_and_components(tmp_path, track):
    motion = build_motion(frames=192, fps=24.0)
    proc = run_score(save(tmp_path / "m.npy", motion), "--features", track)
    assert proc.returncode == 0, proc.stderr
    for name in (*CHECK_NAMES, "musicality: total", "tension_arc", "beat alignment score"):
        assert name in proc.stdout


@pytest.mark.parametrize(
    "content, message",
    [
        (np.zeros((40, 24), np.float32), "(F, 25)"),
        (np.zeros((40, 25), np.int64), "float"),
        (np.array([{"a": 1}], dtype=object), "object"),
    ],
    ids=["channels", "int", "pickle"],
)
def test_bad_motion_file_exits_nonzero_with_a_clear_error(tmp_path, content, message):
    path = tmp_path / "bad.npy"
    np.save(path, content, allow_pickle=content.dtype == object)  # writing a hostile file
    proc = run_score(path, "--json")
    assert proc.returncode == 2
    assert message in proc.stderr and proc.stdout == ""


def test_missing_files_and_conflicting_options_exit_nonzero(tmp_path, track):
    motion = save(tmp_path / "m.npy", build_motion())
    assert run_score(tmp_path / "absent.npy").returncode == 2
    assert run_score(motion, "--features", tmp_path / "absent.audio.npz").returncode == 2
    both = run_score(motion, "--features", track, "--audio", track)
    assert both.returncode == 2 and "not both" in both.stderr


def test_audio_file_is_featurized_first(tmp_path):
    """A real 120 bpm drum loop (4 bars in 8.000 s): tempo and beats come from the analysis."""
    loop = SHARED_DATA / "loops" / "loop_garzul.flac"
    if not loop.is_file():
        pytest.skip(f"real data file {loop} is absent")
    motion = save(tmp_path / "m.npy", build_motion(Song(), frames=240, fps=30.0))
    proc = run_score(motion, "--audio", loop, "--json")
    assert proc.returncode == 0, proc.stderr
    out = strict_json(proc.stdout)
    rate = next(c for c in out["sanity"]["checks"] if c["name"] == "phase_rate")
    assert rate["passed"] is True  # the tracked tempo is 120 bpm, the motion's phase rate
    assert out["musicality"]["confidence"] > 0.5
    assert out["beat_alignment"]["fps"] == 30.0
