"""``generate --edit``: a stretch of an earlier song regenerated with the bundled
model through the real command; every frame outside it kept bit for bit, the seams continuous,
held channel groups and a drawn path kept, what was kept recorded, the earlier folder unchanged."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cc_motiongen.cli import app
from cc_motiongen.commands.generation import generate_to_folder
from cc_motiongen.contract import time_derivative
from cc_motiongen.errors import ConfigError
from cc_motiongen.inference.edit import (
    EditRequest,
    edit_window,
    held_channels,
    seam_jumps,
    stretch_frames,
)
from cc_motiongen.inference.generation import GenerateOptions, edit_request
from cc_motiongen.types import MotionDim
from context_fixtures import write_song

pytestmark = pytest.mark.slow
FAST = ["--candidates", "4", "--steps", "10", "--seed", "0"]
FPS = 30.0


def run(*args: str | Path) -> None:
    done = CliRunner().invoke(app, ["generate", *map(str, args)], catch_exceptions=False)
    assert done.exit_code == 0, done.output


def digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def earlier(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("edit")
    song = write_song(root / "song.wav")
    out = root / "earlier"
    run("--audio", song, "--out", out, *FAST)
    return song, out


def test_edit_keeps_every_other_frame_and_passes_the_seam_checks(earlier, tmp_path) -> None:
    song, source = earlier
    before = digest(source)
    out = tmp_path / "edited"
    run("--audio", song, "--out", out, "--edit", source, "--from", "5", "--to", "9", *FAST[:4],
        "--seed", "7")  # fmt: skip
    assert digest(source) == before  # the earlier result is read, never changed
    old, new = np.load(source / "best.npy"), np.load(out / "best.npy")
    f0, f1 = round(5 * FPS), round(9 * FPS)
    assert old.shape == new.shape
    assert np.array_equal(old[:f0], new[:f0]) and np.array_equal(old[f1:], new[f1:])
    assert not np.array_equal(old[f0:f1], new[f0:f1])  # the stretch was regenerated
    record = json.loads((out / "result.json").read_text())
    assert record["edit"]["frames"] == [f0, f1] and record["edit"]["held_channels"] == []
    assert record["frames"] == old.shape[0]
    # seam checks: each seam is no larger a step than the earlier song's own largest one
    worst = {k: max(s[f"{k}_ratio"] for s in seam_jumps(old, list(range(1, len(old)))))
             for k in ("velocity", "acceleration")}  # fmt: skip
    seams = record["edit"]["seams"]
    assert [s["frame"] for s in seams] == [f0, f1]
    for seam in seams:
        for kind in ("velocity", "acceleration"):
            assert seam[f"{kind}_ratio"] <= worst[kind], (seam, worst)
    # the whole edited song is checked like any generation (the same checks as the earlier)
    checks = {c["name"]: c["passed"] for c in record["candidates"][0]["checks"]}
    earlier_checks = json.loads((source / "result.json").read_text())["candidates"][0]
    assert set(checks) == {c["name"] for c in earlier_checks["checks"]}
    for check in earlier_checks["checks"]:  # what the earlier song passed, the edit passes
        if check["passed"]:
            assert checks[check["name"]] is not False, check["name"]


def test_held_channels_and_a_drawn_path(earlier, tmp_path) -> None:
    song, source = earlier
    old = np.load(source / "best.npy")
    f0, f1 = round(3 * FPS), round(6 * FPS)
    t = np.arange(f1 - f0)[:, None] / FPS
    path = old[f0:f1, MotionDim.POSITION] + np.concatenate([0.2 * t, 0 * t, 0.1 * t], axis=1)
    np.save(tmp_path / "path.npy", path.astype(np.float32))
    out = tmp_path / "held"
    run("--audio", song, "--out", out, "--edit", source, "--from", "3", "--to", "6",
        "--keep-channels", "quaternion", "--path", tmp_path / "path.npy", *FAST)  # fmt: skip
    new = np.load(out / "best.npy")
    assert np.array_equal(new[f0:f1, MotionDim.QUATERNION], old[f0:f1, MotionDim.QUATERNION])
    assert np.array_equal(new[f0:f1, MotionDim.POSITION], path.astype(np.float32))
    velocity = time_derivative(new[:, MotionDim.POSITION].astype(np.float64), FPS)
    np.testing.assert_allclose(new[f0:f1, MotionDim.VELOCITY], velocity[f0:f1], atol=1e-5)
    assert np.array_equal(old[:f0], new[:f0]) and np.array_equal(old[f1:], new[f1:])
    assert not np.array_equal(new[f0:f1, MotionDim.TENSION], old[f0:f1, MotionDim.TENSION])
    edit = json.loads((out / "result.json").read_text())["edit"]
    assert edit["keep_channels"] == ["quaternion"] and edit["path"].endswith("path.npy")
    assert set(edit["held_channels"]) == set(range(0, 13))  # position..quaternion


def test_edit_options_are_checked(earlier, tmp_path) -> None:
    song, source = earlier
    with pytest.raises(ConfigError, match="need --edit"):
        edit_request(None, 1.0, None, None, None)
    with pytest.raises(ConfigError, match="--from and --to"):
        edit_request(source, 1.0, None, None, None)
    with pytest.raises(ConfigError, match="inside the song"):
        stretch_frames(EditRequest(source, 3.0, 3.0), FPS, 300)
    with pytest.raises(ConfigError, match="inside the song"):
        stretch_frames(EditRequest(source, 1.0, 11.0), FPS, 300)
    with pytest.raises(ConfigError, match="unknown channel group"):
        held_channels(("wings",), False)
    with pytest.raises(ConfigError, match="must differ"):
        generate_to_folder(source, _settings(), GenerateOptions(), audio=song,
                           edit=EditRequest(source, 1.0, 2.0))  # fmt: skip
    with pytest.raises(ConfigError, match="give its --audio"):
        generate_to_folder(tmp_path / "x", _settings(), GenerateOptions(),
                           features=source / "x.npz",
                           edit=EditRequest(source, 1.0, 2.0))  # fmt: skip
    assert edit_window(0, 4, 300, 8) == (0, 16) and edit_window(100, 140, 300, 8) == (92, 148)


def _settings():
    from cc_motiongen.config import load_settings

    return load_settings()
