"""A generation folder is written as one set: its data files, then a manifest of their SHA-256
(the checkpoints' mechanism, ``cc_motiongen.manifest``), staged beside the folder and swapped
in whole; a folder whose files differ from its manifest is refused naming the file; the report
is a view re-derived from the data and never makes the manifest untrue."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from stub_model import stub_generation

from cc_motiongen.commands.report import render_report
from cc_motiongen.errors import DataError
from cc_motiongen.manifest import MANIFEST_NAME
from cc_motiongen.output.folder import (
    DATA_NAMES,
    load_generation,
    seal_generation,
    staged_generation,
)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def tree(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture
def earlier(tmp_path: Path) -> Path:
    """An earlier generation folder, staged and swapped in as generate writes it."""
    out = tmp_path / "out"
    with staged_generation(out) as staging:
        stub_generation(staging)
    return out


def test_the_manifest_lists_every_data_file_with_its_sha256(earlier: Path) -> None:
    manifest = json.loads((earlier / MANIFEST_NAME).read_text())
    assert manifest["kind"] == "generation" and set(manifest["files"]) == set(DATA_NAMES)
    for name, entry in manifest["files"].items():
        assert entry == {"bytes": (earlier / name).stat().st_size, "sha256": sha256(earlier / name)}
    assert load_generation(earlier).best.shape[1] == 25


def test_writing_into_an_earlier_folder_replaces_it_whole_and_says_so(earlier: Path) -> None:
    (earlier / "stale.txt").write_text("left by the earlier run")
    notes: list[str] = []
    with staged_generation(earlier, note=notes.append) as staging:
        assert staging.parent == earlier.parent and staging.name.startswith(".tmp-")
        assert (earlier / "stale.txt").exists()  # untouched until the swap
        stub_generation(staging, refine=False)
    assert not (earlier / "stale.txt").exists()  # the whole folder was replaced
    assert notes == [f"note: replaced the earlier generation folder {earlier} as a whole"]
    assert [p.name for p in earlier.parent.iterdir()] == ["out"]  # no staging, no retired copy
    assert load_generation(earlier).result.refinement is None  # the new run's record


def test_a_failed_write_leaves_the_earlier_folder_as_it_was(earlier: Path) -> None:
    before = tree(earlier)
    with pytest.raises(RuntimeError, match="killed"), staged_generation(earlier) as staging:
        (staging / "best.npy").write_bytes(b"half")
        raise RuntimeError("killed between files")
    assert tree(earlier) == before
    assert [p.name for p in earlier.parent.iterdir()] == ["out"]


def test_a_sigkill_between_files_never_mixes_two_runs(earlier: Path) -> None:
    before = tree(earlier)
    script = textwrap.dedent(f"""
        import os, signal
        import numpy as np
        from cc_motiongen.output.folder import staged_generation, npy_bytes
        with staged_generation({str(earlier)!r}) as staging:
            (staging / "best.npy").write_bytes(npy_bytes(np.zeros((7, 25), np.float32)))
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, check=False)
    assert done.returncode == -9, done.stderr.decode()
    assert tree(earlier) == before  # the earlier run whole; the new best.npy only in staging
    load_generation(earlier)
    assert (earlier.parent / ".tmp-out" / "best.npy").exists()
    with staged_generation(earlier) as staging:  # the next write drops the killed staging
        assert list(staging.iterdir()) == []
        stub_generation(staging)
    assert not (earlier.parent / ".tmp-out").exists()


def test_a_file_that_differs_from_the_manifest_is_refused_by_name(earlier: Path) -> None:
    np.save(earlier / "best.npy", np.zeros((12, 25), dtype=np.float32))  # another run's
    with pytest.raises(DataError, match="differs from the manifest") as info:
        load_generation(earlier)
    assert info.value.file == str(earlier / "best.npy")
    (earlier / MANIFEST_NAME).unlink()
    with pytest.raises(DataError, match="no MANIFEST.json") as info:
        load_generation(earlier)
    assert info.value.file == str(earlier)


def test_the_report_rerendered_keeps_the_manifest_true(earlier: Path) -> None:
    manifest = (earlier / MANIFEST_NAME).read_bytes()
    data = {name: (earlier / name).read_bytes() for name in DATA_NAMES}
    for _ in range(2):  # `cc-motiongen report OUT` into the existing folder, twice
        png, html = render_report(earlier)
        assert png.is_file() and html.is_file()
        assert (earlier / MANIFEST_NAME).read_bytes() == manifest
        assert {name: (earlier / name).read_bytes() for name in DATA_NAMES} == data
        load_generation(earlier)  # still complete


def test_sealing_records_a_rewritten_result(earlier: Path) -> None:
    doc = json.loads((earlier / "result.json").read_text())
    doc["input"]["audio"] = "gs://bucket/song.ogg"  # what the catalogue records, then seals
    (earlier / "result.json").write_text(json.dumps(doc))
    with pytest.raises(DataError, match="result.json"):
        load_generation(earlier)
    seal_generation(earlier)
    assert load_generation(earlier).input.audio == "gs://bucket/song.ogg"


def test_the_current_folder_and_the_root_are_never_swapped_away(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cc_motiongen.errors import ConfigError
    from cc_motiongen.output.folder import check_generation_target

    inside = tmp_path / "out" / "inner"
    inside.mkdir(parents=True)
    monkeypatch.chdir(inside)
    for out in (".", "..", "/"):
        with pytest.raises(ConfigError, match="replaced whole") as info:
            check_generation_target(out)
        assert info.value.key == "--out"
    assert check_generation_target("../../other") == tmp_path / "other"  # absolute, beside
