"""Filesystems behind data roots: local folders and ``gs://bucket/prefix`` via fsspec.

One code path serves both. With ``STORAGE_EMULATOR_HOST`` set (tests, local development), GCS
access goes to that endpoint with anonymous credentials, so no client ever looks for cloud
credentials or probes a metadata server; otherwise gcsfs finds credentials the usual way.
``gs://`` needs the ``[gcs]`` extra (gcsfs).
"""

from __future__ import annotations

import os
from typing import Any

from cc_motiongen.errors import DataError

EMULATOR_ENV = "STORAGE_EMULATOR_HOST"
GCS_PROTOCOLS = ("gs://", "gcs://")


def storage_options(root: str) -> dict[str, Any]:
    """fsspec options for ``root``: anonymous access to the emulator when one is configured."""
    host = os.environ.get(EMULATOR_ENV, "")
    if not root.startswith(GCS_PROTOCOLS) or not host:
        return {}
    # gcsfs reads this at import time; its gRPC probe of the emulator would stall ~60 s.
    os.environ.setdefault("GCSFS_EXPERIMENTAL_ZB_HNS_SUPPORT", "false")
    url = host if host.startswith(("http://", "https://")) else f"http://{host}"
    return {"token": "anon", "endpoint_url": url}


def open_filesystem(root: str) -> tuple[Any, str]:
    """``(filesystem, path)`` for a local folder or a ``gs://`` URL, with typed errors."""
    import fsspec

    try:
        fs, path = fsspec.core.url_to_fs(root, **storage_options(root))
    except ImportError as exc:
        raise DataError(
            "reading gs:// needs gcsfs: pip install 'cc-motiongen[gcs]'", file=root
        ) from exc
    except (ValueError, OSError) as exc:
        raise DataError(f"cannot open data root: {exc}", file=root) from exc
    path = path.rstrip("/")
    if is_local(fs):
        path = os.path.realpath(path)
    return fs, path


def is_local(fs: Any) -> bool:
    """Whether an fsspec filesystem is the local disk (symbolic links must then be resolved)."""
    protocol = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
    return "file" in protocol or "local" in protocol


def file_version(info: dict[str, Any] | None) -> str:
    """``size:version`` of a listed file (mtime locally, generation on GCS); ``-`` if absent."""
    if info is None:
        return "-"
    version = info.get("generation") or info.get("mtime") or info.get("etag") or ""
    return f"{info.get('size')}:{version}"
