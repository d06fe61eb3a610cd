"""The one atomic file write of the package: written to a temporary name, then renamed.

A reader sees either the old file or the complete new one, never a half-written file: the bytes
go to a temporary name in the same folder (so the rename stays on one file system), are
fsynced, and the temporary is renamed over the target. On any failure the temporary is
removed. Data files, the feature cache, the normaliser, generation outputs and every file of a
checkpoint folder are written through :func:`write_atomic`; the checkpoint's folder-level
staging and rename (``cc_motiongen.checkpoint.folder``) builds on it and on :func:`fsync_dir`.

This module imports the standard library only, so every layer may use it without a cycle.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

TEMP_PREFIX = ".tmp-"  # hidden, so listings and globs of the folder skip a temporary
TEMP_TOKEN_BYTES = 4  # random suffix: concurrent writers of one target never share a temporary
NEW_FILE_MODE = 0o666  # as open(): the process umask decides the final permissions


def write_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: temporary in the same folder, fsync, rename."""
    path = Path(path)
    tmp = path.with_name(f"{TEMP_PREFIX}{path.name}.{secrets.token_hex(TEMP_TOKEN_BYTES)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, NEW_FILE_MODE)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def fsync_dir(path: str | Path) -> None:
    """Make a folder's entries (a rename, a new file) durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
