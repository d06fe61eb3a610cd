"""The checkpoint folder format: manifest, strict JSON, SHA-256 and the atomic folder write.

Every folder (a training checkpoint or an exported model) holds its data files and a
``MANIFEST.json`` written last: schema version, kind, step, and the size and SHA-256 of every
file. A folder is written into a staging folder ``.tmp-<name>`` beside the final one (every file
through :func:`cc_motiongen.atomic.write_atomic`, so fsynced), then renamed into place by a
:class:`CheckpointStorage`; a folder without a valid manifest is never read. JSON is parsed
strictly (no NaN / Infinity constants, an object at the top) and nothing is ever unpickled.
The mechanism is the one of every folder written as a set (``cc_motiongen.manifest``, shared
with generation folders); this module binds it to the checkpoint kinds and CheckpointError.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any, Protocol

from cc_motiongen import manifest as shared
from cc_motiongen.atomic import write_atomic
from cc_motiongen.errors import CheckpointError
from cc_motiongen.manifest import (
    MANIFEST_NAME,
    RETIRED_PREFIX,
    SCHEMA_VERSION,
    STAGING_PREFIX,
    file_entry,
    json_bytes,
    staging_folder,
)

__all__ = [
    "MANIFEST_NAME",
    "RETIRED_PREFIX",
    "SCHEMA_VERSION",
    "STAGING_PREFIX",
    "file_entry",
    "json_bytes",
    "staging_folder",
]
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

# ---------------------------------------------------------------- the shared mechanism, bound
# to the checkpoint kinds and CheckpointError (cc_motiongen.manifest)


def _required(kind: str | None) -> dict[str, tuple[str, ...]]:
    return dict(REQUIRED_FILES) if kind is None else {kind: REQUIRED_FILES[kind]}


def parse_json(data: bytes, file: str | Path) -> dict[str, Any]:
    """The JSON object in ``data``; NaN / Infinity and non-objects are refused (errors name
    ``file``)."""
    return shared.parse_json(data, file, CheckpointError)


def parse_manifest(data: bytes, path: str | Path, kind: str | None = None) -> dict[str, Any]:
    """Parse and check a manifest document: schema, kind, the required files and their names.

    ``path`` only names the manifest in errors (a local file or a ``gs://`` object).
    """
    return shared.parse_manifest(data, path, _required(kind), CheckpointError)


def read_manifest(folder: Path, kind: str | None = None) -> dict[str, Any]:
    """Parse and check a folder's manifest: schema, kind, file names and sizes (not hashes)."""
    return shared.read_manifest(folder, _required(kind), CheckpointError)


def verified(path: Path, data: bytes, manifest: dict[str, Any]) -> bytes:
    """``data`` of the file ``path`` if its SHA-256 is the manifest's, else a CheckpointError."""
    return shared.verified(path, data, manifest, CheckpointError)


def read_verified(folder: Path, manifest: dict[str, Any], name: str) -> bytes:
    """The bytes of ``folder / name``, checked against the manifest's SHA-256."""
    return verified(folder / name, (folder / name).read_bytes(), manifest)


def verify_folder(folder: Path, kind: str | None = None) -> dict[str, Any]:
    """The manifest of ``folder`` after checking every listed file's size and SHA-256."""
    return shared.verify_folder(folder, _required(kind), CheckpointError)


# ---------------------------------------------------------------- the atomic folder write


class CheckpointStorage(Protocol):
    """Where finished folders go. Local now; a cloud mirror can wrap it (upload after commit)."""

    def commit(self, staging: Path, final: Path) -> None: ...

    def remove(self, final: Path) -> None: ...


class LocalStorage:
    """Atomic local commit: fsync the staged folder, rename it into place, fsync the parent."""

    def commit(self, staging: Path, final: Path) -> None:
        shared.commit_folder(staging, final)  # an earlier folder: a re-export, a re-written step

    def remove(self, final: Path) -> None:
        shutil.rmtree(final, ignore_errors=True)


def write_manifest(staging: Path, kind: str, step: int, files: dict[str, dict[str, Any]]) -> None:
    """The last file of a folder: once it is there, the folder is complete."""
    shared.write_manifest_file(staging, shared.manifest_doc(kind, files, step=step))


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
