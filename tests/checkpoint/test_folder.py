"""The folder format: staged atomic write, manifest checks, SHA-256 verification, strict JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cc_motiongen.checkpoint.folder import (
    KIND_MODEL,
    MANIFEST_NAME,
    MODEL_FILES,
    SCHEMA_VERSION,
    STAGING_PREFIX,
    LocalStorage,
    parse_json,
    parse_manifest,
    verify_folder,
    write_folder,
)
from cc_motiongen.errors import CheckpointError

PAYLOAD = {name: f"contents of {name}".encode() for name in MODEL_FILES}


def _write(final: Path, payload: dict[str, bytes] = PAYLOAD) -> Path:
    return write_folder(final, KIND_MODEL, 3, payload, LocalStorage())


def test_a_folder_round_trips_with_a_manifest_of_sizes_and_hashes(tmp_path: Path) -> None:
    final = _write(tmp_path / "model")
    manifest = verify_folder(final, KIND_MODEL)
    assert (manifest["schema_version"], manifest["kind"], manifest["step"]) == (
        SCHEMA_VERSION,
        KIND_MODEL,
        3,
    )
    assert set(manifest["files"]) == set(MODEL_FILES)
    assert manifest["files"]["config.json"]["bytes"] == len(PAYLOAD["config.json"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]  # no staging left behind


def test_rewriting_replaces_the_folder_and_drops_a_stale_staging_folder(tmp_path: Path) -> None:
    final = tmp_path / "model"
    _write(final)
    stale = tmp_path / f"{STAGING_PREFIX}model"
    stale.mkdir()
    (stale / "half.bin").write_bytes(b"left by a killed write")
    _write(final, {**PAYLOAD, "config.json": b"new"})
    assert (final / "config.json").read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]
    verify_folder(final)


def test_a_changed_byte_is_caught_by_the_hash_and_named(tmp_path: Path) -> None:
    final = _write(tmp_path / "model")
    data = bytearray((final / "config.json").read_bytes())
    data[0] ^= 1  # same size: only the SHA-256 can tell
    (final / "config.json").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="differs from the manifest") as info:
        verify_folder(final)
    assert info.value.key == "sha256" and info.value.file == str(final / "config.json")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"schema_version": 99}, "unsupported folder schema"),
        ({"kind": "checkpoint"}, "manifest does not list every file"),
        ({"kind": "pickle"}, "wrong folder kind"),
        ({"files": {"../escape": {"sha256": "0"}}}, "does not list every file"),
    ],
)
def test_a_bad_manifest_is_refused(tmp_path: Path, edit: dict, message: str) -> None:
    final = _write(tmp_path / "model")
    doc = json.loads((final / MANIFEST_NAME).read_text()) | edit
    with pytest.raises(CheckpointError, match=message):
        parse_manifest(json.dumps(doc).encode(), final / MANIFEST_NAME)


def test_a_manifest_naming_a_file_outside_the_folder_is_refused(tmp_path: Path) -> None:
    final = _write(tmp_path / "model")
    doc = json.loads((final / MANIFEST_NAME).read_text())
    doc["files"]["../escape"] = {"bytes": 1, "sha256": "0"}
    with pytest.raises(CheckpointError, match="invalid file") as info:
        parse_manifest(json.dumps(doc).encode(), final / MANIFEST_NAME)
    assert info.value.found == "../escape"


@pytest.mark.parametrize("text", ['{"a": NaN}', '{"a": Infinity}', "[1, 2]", "\xff"])
def test_strict_json_refuses_constants_and_non_objects(text: str) -> None:
    with pytest.raises(CheckpointError, match="JSON") as info:
        parse_json(text.encode("latin-1"), "state.json")
    assert info.value.file == "state.json"
