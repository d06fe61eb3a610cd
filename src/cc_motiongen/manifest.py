"""A folder written as one set: its files, then a ``MANIFEST.json`` written last.

The one mechanism behind training checkpoints, exported models (``checkpoint.folder``) and
generation folders (``output.folder``). A folder is written into a staging folder
``.tmp-<name>`` beside the final one, every file through :func:`cc_motiongen.atomic.write_atomic`
(so fsynced), then the manifest (schema version, kind, and the size and SHA-256 of every file),
then the staging folder is renamed into place (:func:`commit_folder`; an earlier folder of that
name is moved aside first and removed after). A reader checks the manifest before it trusts a
file: a folder without one, or whose files differ from it, is refused naming the file. JSON is
parsed strictly (no NaN / Infinity constants, an object at the top) and nothing is unpickled.

Each caller binds the kinds it reads (their required files) and its error type (a
:class:`~cc_motiongen.errors.CheckpointError` for a checkpoint, a ``DataError`` for a
generation folder). This module imports only the floor, so every layer may use it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cc_motiongen.atomic import fsync_dir, write_atomic
from cc_motiongen.errors import CCMGError

SCHEMA_VERSION = 1
MANIFEST_NAME = "MANIFEST.json"
STAGING_PREFIX = ".tmp-"
RETIRED_PREFIX = ".old-"
Required = Mapping[str, tuple[str, ...]]  # kind -> the files a folder of that kind must list
_FILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")

# ---------------------------------------------------------------- strict JSON


def json_bytes(doc: Any) -> bytes:
    """Strict (no NaN), indented, key-sorted JSON: the bytes of a manifest."""
    return json.dumps(doc, allow_nan=False, indent=1, sort_keys=True).encode("utf-8")


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"non-finite constant {name} is not strict JSON")


def parse_json(data: bytes, file: str | Path, error: type[CCMGError] = CCMGError) -> dict[str, Any]:
    """The JSON object in ``data``; NaN / Infinity and non-objects are refused with ``error``
    naming ``file``."""
    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise error(
            f"not a strict JSON file ({exc}); it may have been replaced or corrupted",
            file=file,
            expected="strict JSON (no NaN or Infinity)",
            found=type(exc).__name__,
        ) from exc
    if not isinstance(doc, dict):
        raise error(
            "JSON file must hold an object",
            file=file,
            expected="a JSON object",
            found=type(doc).__name__,
        )
    return doc


# ---------------------------------------------------------------- manifest and SHA-256


def file_entry(data: bytes) -> dict[str, Any]:
    """The manifest's record of one file: its size and SHA-256."""
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def parse_manifest(
    data: bytes, path: str | Path, required: Required, error: type[CCMGError]
) -> dict[str, Any]:
    """Parse and check a manifest document: schema, kind (one of ``required``), the kind's
    required files and every file name. ``path`` only names the manifest in errors."""
    doc = parse_json(data, path, error)
    if doc.get("schema_version") != SCHEMA_VERSION:
        raise error(
            "unsupported folder schema",
            file=path,
            key="schema_version",
            expected=SCHEMA_VERSION,
            found=doc.get("schema_version"),
        )
    if doc.get("kind") not in required:
        raise error(
            "wrong folder kind", file=path, expected=" or ".join(required), found=doc.get("kind")
        )
    files = doc.get("files")
    if not isinstance(files, dict) or not set(required[doc["kind"]]) <= set(files):
        raise error("manifest does not list every file", file=path, expected=required[doc["kind"]])
    for name, info in files.items():
        bad_info = not isinstance(info, dict) or not isinstance(info.get("sha256"), str)
        if not _FILE_NAME.match(name) or name == MANIFEST_NAME or bad_info:
            raise error("manifest names an invalid file", file=path, found=name)
    return doc


def read_manifest(folder: Path, required: Required, error: type[CCMGError]) -> dict[str, Any]:
    """Parse and check a folder's manifest: schema, kind, file names and sizes (not hashes)."""
    path = folder / MANIFEST_NAME
    if not path.is_file():
        raise error(
            f"folder has no {MANIFEST_NAME} (incomplete write?)",
            file=folder,
            expected=f"a folder whose {MANIFEST_NAME} lists its files",
        )
    doc = parse_manifest(path.read_bytes(), path, required, error)
    for name, info in doc["files"].items():
        target = folder / name
        if target.is_symlink() or not target.is_file():
            raise error("file listed in the manifest is missing", file=target)
        if target.stat().st_size != info.get("bytes"):
            raise error(
                "file size differs from the manifest",
                file=target,
                expected=info.get("bytes"),
                found=target.stat().st_size,
            )
    return doc


def verified(path: Path, data: bytes, manifest: dict[str, Any], error: type[CCMGError]) -> bytes:
    """``data`` of the file ``path`` if its SHA-256 is the manifest's, else ``error``."""
    digest = hashlib.sha256(data).hexdigest()
    expected = manifest["files"][path.name]["sha256"]
    if digest != expected:
        raise error(
            "file content differs from the manifest (replaced or corrupted); refusing to load",
            file=path,
            key="sha256",
            expected=expected,
            found=digest,
        )
    return data


def verify_folder(folder: Path, required: Required, error: type[CCMGError]) -> dict[str, Any]:
    """The manifest of ``folder`` after checking every listed file's size and SHA-256."""
    manifest = read_manifest(folder, required, error)
    for name in manifest["files"]:
        verified(folder / name, (folder / name).read_bytes(), manifest, error)
    return manifest


# ---------------------------------------------------------------- the atomic folder write


def staging_folder(final: Path) -> Path:
    """A fresh, empty staging folder beside ``final`` (one left by a killed write is dropped)."""
    staging = final.with_name(STAGING_PREFIX + final.name)
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    return staging


def manifest_doc(kind: str, files: dict[str, dict[str, Any]], **header: Any) -> dict[str, Any]:
    """The manifest: schema version, kind, the caller's header fields, then the files."""
    return {"schema_version": SCHEMA_VERSION, "kind": kind, **header, "files": files}


def write_manifest_file(staging: Path, doc: dict[str, Any]) -> None:
    """The last file of a folder: once it is there, the folder is complete."""
    write_atomic(staging / MANIFEST_NAME, json_bytes(doc))


def commit_folder(staging: Path, final: Path) -> bool:
    """Fsync the staged folder and rename it into place as a whole; an earlier ``final`` is
    moved aside first and removed after. True when an earlier ``final`` was replaced."""
    fsync_dir(staging)
    retired = final.with_name(RETIRED_PREFIX + final.name)
    replaced = final.exists()
    if replaced:
        shutil.rmtree(retired, ignore_errors=True)
        os.rename(final, retired)
    os.rename(staging, final)
    fsync_dir(final.parent)
    shutil.rmtree(retired, ignore_errors=True)
    return replaced
