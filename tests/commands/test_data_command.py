"""``synth-data --tracks 0 --audio --mocap``: what the command says it wrote is what is on disk."""

from __future__ import annotations

import shutil
from pathlib import Path

from cli_runner import cli
from real_data import shared_data


def test_synth_data_with_no_synthesised_tracks_names_the_tracks_it_wrote(tmp_path: Path) -> None:
    music, takes = tmp_path / "music", tmp_path / "takes"
    music.mkdir()
    takes.mkdir()
    shutil.copy(shared_data("loops") / "loop_garzul.flac", music / "garzul.flac")
    shutil.copy(shared_data("mocap") / "131_01.bvh", takes / "131_01.bvh")
    out = tmp_path / "corpus"
    done = cli("synth-data", "--tracks", "0", "--audio", music, "--mocap", takes, "--out", out)
    assert done.returncode == 0, done.stderr
    written = sorted(p.name for p in out.iterdir() if p.is_dir())
    capture = [name for name in written if name.startswith("mocap-")]
    assert "real-garzul" in written and capture, written
    lines = done.stdout.splitlines()
    music_line = f"wrote {len(written) - len(capture)} tracks on real music"
    assert lines[0] == (
        f"{music_line} and {len(capture)} capture tracks re-timed to it to {out}"
    ), done.stdout
    assert not any(line.startswith("wrote 0 tracks") for line in lines), done.stdout
