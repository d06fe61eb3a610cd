"""``scripts/train_bundled.sh``, the one command that trains the bundled model, run
for real on a tiny shared-data folder: one loop to train on, one held-out recording that must
never enter the corpus, one CMU take of each mocap folder (subject 131; subject 05 on the
CC_Base skeleton), 2 synthesised tracks, 2 dancers coupled to the loop and 2 optimizer
steps."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / ".." / "shared" / "data"
LOOP = DATA / "loops" / "loop_garzul.flac"
HELD_OUT = DATA / "music" / "Kevin_MacLeod_-_Vibe_Ace.ogg"
TAKE = DATA / "mocap" / "131_01.bvh"
DANCE = DATA / "mocap-dance" / "cmu_05_03.bvh"


def run_script(out: Path, shared: Path) -> subprocess.CompletedProcess[str]:
    env = {
        **os.environ,
        "TRACKS": "2",
        "COUPLINGS": "2",
        "CCMG_RUN__MAX_STEPS": "2",
        "BUNDLED_CLI": str(Path(sys.executable).parent / "cc-motiongen"),
    }
    script = REPO / "scripts" / "train_bundled.sh"
    return subprocess.run(
        ["bash", str(script), str(out), str(shared)], env=env, capture_output=True, text=True
    )


def test_the_script_builds_the_corpus_holds_out_and_trains(tmp_path: Path) -> None:
    if not all(p.is_file() for p in (LOOP, HELD_OUT, TAKE, DANCE)):
        pytest.skip(f"the shared data is absent under {DATA}")
    shared = tmp_path / "shared"
    pairs = (("loops", LOOP), ("music", HELD_OUT), ("mocap", TAKE), ("mocap-dance", DANCE))
    for folder, file in pairs:
        (shared / folder).mkdir(parents=True)
        (shared / folder / file.name).symlink_to(file.resolve())
    out = tmp_path / "out"
    done = run_script(out, shared)
    assert done.returncode == 0, done.stderr[-2000:]
    tracks = sorted(p.name for p in (out / "corpus").iterdir() if p.is_dir())
    assert tracks == [
        "mocap-131_01-loop_garzul",
        "mocap-cmu_05_03-loop_garzul",
        "real-loop_garzul",
        "real-loop_garzul-2",
        "synth-0000",
        "synth-0001",
    ]
    assert [p.name for p in (out / "heldout-music").iterdir()] == [HELD_OUT.name]
    assert [p.name for p in (out / "train-music").iterdir()] == [LOOP.name]
    model = out / "run" / "model"
    assert {p.name for p in model.iterdir()} >= {"model.safetensors", "config.json"}
    assert "s of wall time" in done.stdout


def test_a_shared_folder_without_the_data_is_refused(tmp_path: Path) -> None:
    done = run_script(tmp_path / "out", tmp_path / "nowhere")
    assert done.returncode == 2
    assert "nowhere/music" in done.stderr and "expected the shared data" in done.stderr
    assert not (tmp_path / "out").exists()  # nothing written before the check
