"""Paths checked before the work. An input file that is a folder is called a folder, not "not
found" (:func:`check_input_file`). A command that will write a file or a folder learns
that it cannot (a file where a folder goes, a folder under a file, a folder it may not write,
a missing parent folder) before it spends a second generating.

Writability is probed by creating (and removing) a temporary file in the nearest existing
folder, as the write itself will: permission bits say nothing for a privileged user or a
read-only file system. Errors are :class:`~cc_motiongen.errors.ConfigError` naming the path,
the option, what was expected and what was found. Imports only the floor.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from cc_motiongen.errors import CCMGError, ConfigError, DataError


def _nearest_existing(path: Path) -> Path:
    """``path`` itself or its nearest existing ancestor."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path.cwd()


def _check_writable(folder: Path, path: Path, key: str) -> None:
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ConfigError(
            "the output cannot be written there",
            file=path,
            key=key,
            expected=f"a writable folder {folder}",
            found=exc.strerror or type(exc).__name__,
        ) from exc


def check_output_folder(path: str | Path, key: str = "--out") -> Path:
    """``path`` as a folder to write into (created if absent): not a file, not under a file,
    writable."""
    path = Path(path)
    existing = _nearest_existing(path)
    if not existing.is_dir():
        where = "is a file" if existing == path else f"lies under the file {existing}"
        raise ConfigError(
            f"the output folder {where}",
            file=path,
            key=key,
            expected="a folder (or a path to create one)",
            found=f"a file: {existing}",
        )
    _check_writable(existing, path, key)
    return path


def check_output_place(root: str) -> None:
    """A local output folder checked as :func:`check_output_folder`; a bucket URL
    (``gs://...``) is not checked here (its errors come when it is first written)."""
    if "://" not in root:
        check_output_folder(root)


def check_output_file(path: str | Path, key: str) -> Path:
    """``path`` as a file to write: its folder exists and is writable, and it is not a folder."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(
            "the output file is a folder",
            file=path,
            key=key,
            expected="a file path",
            found="a directory",
        )
    parent = path.parent
    if not parent.is_dir():
        found = "a file" if parent.exists() else "no such folder"
        raise ConfigError(
            "the output file's folder does not exist",
            file=path,
            key=key,
            expected=f"an existing folder {parent}",
            found=found,
        )
    _check_writable(parent, path, key)
    return path


def check_input_file(
    path: str | Path, what: str, error: type[CCMGError] = DataError, expected: str = "a file"
) -> Path:
    """``path`` as an existing file to read; a folder or nothing there is ``error`` saying
    which (``what`` names the file: "audio file", "motion file", ...)."""
    path = Path(path)
    if path.is_file():
        return path
    if path.is_dir():
        raise error(
            f"the {what} is a folder, not a file", file=path, expected=expected, found="a directory"
        )
    raise error(f"{what} not found", file=path, expected=expected, found="no such file")
