"""The checkpoint folder format: manifest, strict JSON, SHA-256 and the atomic folder write.

Every folder (a training checkpoint or an exported model) holds its data files and a
``MANIFEST.json`` written last: schema version, kind, step, and the size and SHA-256 of every
file. A folder is written into a staging folder ``.tmp-<name>`` beside the final one (every file
through :func:`cc_motiongen.atomic.write_atomic`, so fsynced), then renamed into place by a
:class:`CheckpointStorage`; a folder without a valid manifest is never read. JSON is parsed
strictly (no NaN / Infinity constants, an object at the top) and nothing is ever unpickled.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any, Protocol

from cc_motiongen.atomic import fsync_dir, write_atomic
from cc_motiongen.errors import CheckpointError

SCHEMA_VERSION = 1
MANIFEST_NAME = "MANIFEST.json"
STAGING_PREFIX = ".tmp-"
RETIRED_PREFIX = ".old-"
KIND_CHECKPOINT = "checkpoint"
KIND_MODEL = "model"
CHECKPOINT_FILES = (
    "model.safetensors",
    "ema.safetensors",
    "optimizer.safetensors",
    "rng.safetensors",
    "state.json",
    "config.json",
    "normalizer.json",
)
MODEL_FILES = ("model.safetensors", "config.json", "normalizer.json")
REQUIRED_FILES = {KIND_CHECKPOINT: CHECKPOINT_FILES, KIND_MODEL: MODEL_FILES}
_FILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")

# ---------------------------------------------------------------- strict JSON


def json_bytes(doc: Any) -> bytes:
    """Strict (no NaN), indented, key-sorted JSON: the bytes every JSON file of a folder holds."""
    return json.dumps(doc, allow_nan=False, indent=1, sort_keys=True).encode("utf-8")


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"non-finite constant {name} is not strict JSON")


def parse_json(data: bytes, file: str | Path) -> dict[str, Any]:
    """The JSON object in ``data``; NaN / Infinity and non-objects are refused (errors name
    ``file``)."""
    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise CheckpointError(
            f"not a strict JSON file ({exc}); it may have been replaced or corrupted", file=file
        ) from exc
    if not isinstance(doc, dict):
        raise CheckpointError("JSON file must hold an object", file=file, found=type(doc).__name__)
    return doc


# ---------------------------------------------------------------- manifest and SHA-256


def file_entry(data: bytes) -> dict[str, Any]:
    """The manifest's record of one file: its size and SHA-256."""
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def parse_manifest(data: bytes, path: str | Path, kind: str | None = None) -> dict[str, Any]:
    """Parse and check a manifest document: schema, kind, the required files and their names.

    ``path`` only names the manifest in errors (a local file or a ``gs://`` object).
    """
    doc = parse_json(data, path)
    if doc.get("schema_version") != SCHEMA_VERSION:
        raise CheckpointError(
            "unsupported checkpoint schema",
            file=path,
            key="schema_version",
            expected=SCHEMA_VERSION,
            found=doc.get("schema_version"),
        )
    allowed = tuple(REQUIRED_FILES) if kind is None else (kind,)
    if doc.get("kind") not in allowed:
        raise CheckpointError(
            "wrong folder kind", file=path, expected=" or ".join(allowed), found=doc.get("kind")
        )
    required = REQUIRED_FILES[doc["kind"]]
    files = doc.get("files")
    if not isinstance(files, dict) or not set(required) <= set(files):
        raise CheckpointError("manifest does not list every file", file=path, expected=required)
    for name, info in files.items():
        bad_info = not isinstance(info, dict) or not isinstance(info.get("sha256"), str)
        if not _FILE_NAME.match(name) or name == MANIFEST_NAME or bad_info:
            raise CheckpointError("manifest names an invalid file", file=path, found=name)
    return doc


def read_manifest(folder: Path, kind: str | None = None) -> dict[str, Any]:
    """Parse and check a folder's manifest: schema, kind, file names and sizes (not hashes)."""
    path = folder / MANIFEST_NAME
    if not path.is_file():
        raise CheckpointError("folder has no MANIFEST.json (incomplete write?)", file=folder)
    doc = parse_manifest(path.read_bytes(), path, kind)
    for name, info in doc["files"].items():
        target = folder / name
        if target.is_symlink() or not target.is_file():
            raise CheckpointError("file listed in the manifest is missing", file=target)
        if target.stat().st_size != info.get("bytes"):
            raise CheckpointError(
                "file size differs from the manifest",
                file=target,
                expected=info.get("bytes"),
                found=target.stat().st_size,
            )
    return doc


def verified(path: Path, data: bytes, manifest: dict[str, Any]) -> bytes:
    """``data`` of the file ``path`` if its SHA-256 is the manifest's, else a CheckpointError."""
    digest = hashlib.sha256(data).hexdigest()
    expected = manifest["files"][path.name]["sha256"]
    if digest != expected:
        raise CheckpointError(
            "file content differs from the manifest (replaced or corrupted); refusing to load",
            file=path,
            key="sha256",
            expected=expected,
            found=digest,
        )
    return data


def read_verified(folder: Path, manifest: dict[str, Any], name: str) -> bytes:
    """The bytes of ``folder / name``, checked against the manifest's SHA-256."""
    return verified(folder / name, (folder / name).read_bytes(), manifest)


def verify_folder(folder: Path, kind: str | None = None) -> dict[str, Any]:
    """The manifest of ``folder`` after checking every listed file's size and SHA-256."""
    manifest = read_manifest(folder, kind)
    for name in manifest["files"]:
        read_verified(folder, manifest, name)
    return manifest


# ---------------------------------------------------------------- the atomic folder write


class CheckpointStorage(Protocol):
    """Where finished folders go. Local now; a cloud mirror can wrap it (upload after commit)."""

    def commit(self, staging: Path, final: Path) -> None: ...

    def remove(self, final: Path) -> None: ...


class LocalStorage:
    """Atomic local commit: fsync the staged folder, rename it into place, fsync the parent."""

    def commit(self, staging: Path, final: Path) -> None:
        fsync_dir(staging)
        retired = final.with_name(RETIRED_PREFIX + final.name)
        if final.exists():  # re-export of the model, or a step re-written after a resume
            shutil.rmtree(retired, ignore_errors=True)
            os.rename(final, retired)
        os.rename(staging, final)
        fsync_dir(final.parent)
        shutil.rmtree(retired, ignore_errors=True)

    def remove(self, final: Path) -> None:
        shutil.rmtree(final, ignore_errors=True)


def staging_folder(final: Path) -> Path:
    """A fresh, empty staging folder beside ``final`` (one left by a killed write is dropped)."""
    staging = final.with_name(STAGING_PREFIX + final.name)
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def write_manifest(staging: Path, kind: str, step: int, files: dict[str, dict[str, Any]]) -> None:
    """The last file of a folder: once it is there, the folder is complete."""
    doc = {"schema_version": SCHEMA_VERSION, "kind": kind, "step": step, "files": files}
    write_atomic(staging / MANIFEST_NAME, json_bytes(doc))


def write_folder(
    final: Path, kind: str, step: int, payload: dict[str, bytes], storage: CheckpointStorage
) -> Path:
    """Stage every file (fsynced), then the manifest, then commit the folder atomically."""
    staging = staging_folder(final)
    for name, data in payload.items():
        write_atomic(staging / name, data)
    write_manifest(staging, kind, step, {name: file_entry(data) for name, data in payload.items()})
    storage.commit(staging, final)
    return final
