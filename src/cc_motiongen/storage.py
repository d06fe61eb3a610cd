"""The one way to storage: local folders, ``gs://`` buckets and other fsspec URLs.

Data roots (:mod:`cc_motiongen.data.loader`), the audio of the built-in dancer
(:mod:`cc_motiongen.data.synth_real`), a catalogue's songs and ``OUT``
(:mod:`cc_motiongen.commands.catalogue_store`) and the checkpoint mirror
(:mod:`cc_motiongen.training.cloud`) all reach storage through this module, and no other module
imports a storage client:

- :func:`filesystem` gives the fsspec filesystem and path of a URL: the local disk for a plain
  path, gcsfs for ``gs://`` (the ``[gcs]`` extra), and whatever fsspec package is installed for
  another protocol (``s3://`` with s3fs, ...).
- :func:`create_file` uploads a file create-only (on GCS ``ifGenerationMatch=0``).
- :func:`as_os_error` is the one translation of a storage failure into ``FileNotFoundError``,
  ``FileExistsError``, ``PermissionError`` or ``OSError``; :func:`failures` turns it into the
  caller's typed error naming the URL (and, for a permission, the role that is needed).

Transient errors (HTTP 408, 429 and 5xx, connection resets, an expired token) are retried by
gcsfs itself, with exponential backoff, up to 6 tries per request; what reaches the caller is
permanent or out of retries. With ``STORAGE_EMULATOR_HOST`` set (tests, local development), GCS
access goes to that endpoint with anonymous credentials, so no client ever looks for cloud
credentials or probes a metadata server; otherwise gcsfs finds credentials the usual way.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from cc_motiongen.errors import CCMGError

EMULATOR_ENV = "STORAGE_EMULATOR_HOST"
GCS_PROTOCOLS = ("gs://", "gcs://")
READER_ROLE = "roles/storage.objectViewer"  # what reading data or songs needs on a bucket
WRITER_ROLE = "roles/storage.objectUser"  # what writing checkpoints or a catalogue needs
GCS_EXTRA = "pip install 'cc-motiongen[gcs]'"
_PERMISSION_CODES = (401, 403)


def storage_options(url: str) -> dict[str, Any]:
    """fsspec options for ``url``: anonymous access to the emulator when one is configured."""
    host = os.environ.get(EMULATOR_ENV, "")
    if not url.startswith(GCS_PROTOCOLS) or not host:
        return {}
    # gcsfs reads this at import time; its gRPC probe of the emulator would stall ~60 s.
    os.environ.setdefault("GCSFS_EXPERIMENTAL_ZB_HNS_SUPPORT", "false")
    endpoint = host if host.startswith(("http://", "https://")) else f"http://{host}"
    return {"token": "anon", "endpoint_url": endpoint}


def filesystem(url: str) -> tuple[Any, str]:
    """``(filesystem, path)`` of a local folder or an fsspec URL (``gs://bucket/prefix``).

    A local path is resolved (symbolic links followed); a remote one is ``bucket/prefix``
    without a trailing slash. Raises ``ImportError`` naming the package a protocol needs and
    ``OSError`` for a URL fsspec cannot open (both turned into a typed error by
    :func:`failures`).
    """
    import fsspec

    try:
        fs, path = fsspec.core.url_to_fs(url, **storage_options(url))
    except ImportError as exc:
        hint = f" ({GCS_EXTRA})" if url.startswith(GCS_PROTOCOLS) else ""
        raise ImportError(f"{exc}{hint}") from exc
    except ValueError as exc:  # an unknown protocol, a malformed URL
        raise OSError(str(exc)) from exc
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


def create_file(fs: Any, local: Path, path: str) -> None:
    """Upload ``local`` as the new object ``path``, create only (GCS: ``ifGenerationMatch=0``).

    The precondition makes gcsfs's retries safe: when a retried request finds the object that
    its own first try had written, the object holds exactly ``local``'s bytes and the upload is
    done. An object of other content raises ``FileExistsError`` (someone else writes there).
    The object is compared by size, then byte for byte (it is read back only in this rare
    case), so the check holds on any filesystem, whatever checksums it lists.
    """
    try:
        fs.put_file(str(local), path, mode="create")
    except FileExistsError:
        fs.invalidate_cache(path)
        size = local.stat().st_size
        if int(fs.info(path)["size"]) != size or bytes(fs.cat_file(path)) != local.read_bytes():
            raise


# ---------------------------------------------------------------- failures


def _gcs_failure(exc: BaseException) -> OSError | None:
    """What gcsfs raises besides ``OSError`` once out of retries, translated (nothing can be
    a gcsfs exception before gcsfs is imported: fsspec imports it for the first ``gs://``)."""
    if "gcsfs" not in sys.modules:
        return None
    import aiohttp
    from gcsfs.retry import ChecksumError, HttpError
    from google.auth.exceptions import GoogleAuthError

    text = f"{type(exc).__name__}: {exc}"
    if isinstance(exc, GoogleAuthError):
        return PermissionError(f"no usable credentials: {text}")
    if isinstance(exc, HttpError) and exc.code in _PERMISSION_CODES:
        return PermissionError(text)
    if isinstance(exc, HttpError | ChecksumError | aiohttp.ClientError):
        return OSError(text)
    return None


def as_os_error(exc: BaseException) -> OSError | None:
    """A storage failure as ``FileNotFoundError`` (404), ``FileExistsError`` (a create-only
    upload's 412), ``PermissionError`` (401, 403, no usable credentials) or ``OSError`` (any
    other, after the client's retries); None when ``exc`` is not a storage failure."""
    if isinstance(exc, FileNotFoundError | FileExistsError | PermissionError):
        return exc
    if isinstance(exc, OSError):
        forbidden = str(exc).startswith("Forbidden")  # gcsfs's words for a 403
        return PermissionError(str(exc)) if forbidden else exc
    return _gcs_failure(exc)


def _reason(failure: OSError, url: str, role: str) -> str:
    remote = "://" in url
    if isinstance(failure, FileNotFoundError):
        return f"not found{' (does the bucket exist?)' if remote else ''}: {failure}"
    if isinstance(failure, PermissionError):
        needed = f"; the service account needs {role} on the bucket" if remote else ""
        return f"permission denied{needed}: {failure}"
    return str(failure)


@contextmanager
def failures(
    action: str, url: str, error: type[CCMGError], role: str = READER_ROLE
) -> Iterator[None]:
    """Turn a storage failure in the block into ``error`` naming ``url``: ``cannot <action>:``
    and why (not found, permission denied with ``role``, a missing package, the client's
    words). Any other exception, a typed error of the package included, passes through."""
    try:
        yield
    except ImportError as exc:
        raise error(f"cannot {action}: {exc}", file=url) from exc
    except Exception as exc:
        failure = as_os_error(exc)
        if failure is None:
            raise
        raise error(f"cannot {action}: {_reason(failure, url, role)}", file=url) from exc
