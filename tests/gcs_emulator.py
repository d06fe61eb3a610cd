"""A real GCS endpoint for tests: gcp-storage-emulator on 127.0.0.1 (reusable by any test).

Usage::

    from gcs_emulator import create_bucket, gcs_emulator, upload_folder

    with gcs_emulator() as host:              # sets STORAGE_EMULATOR_HOST for the block
        create_bucket(host, "corpus")
        upload_folder(host, local_dir, "corpus", "prefix")
        ...  PhraseLoader("gs://corpus/prefix") ...

or the ``gcs_host`` pytest fixture (``from gcs_emulator import gcs_host`` in a test module or a
conftest). ``mode="process"`` runs the emulator as a subprocess instead of a thread of the test
process (for tests whose own process is busy, e.g. blocking torchrun launches; the thread mode is
faster to start and fine otherwise).

The emulator is made to honour the create-only precondition of an upload
(``ifGenerationMatch=0``: HTTP 412 when the object exists), which gcp-storage-emulator ignores
and GCS enforces; the checkpoint mirror's create-only uploads then meet the answer they get
from GCS (:func:`honour_create_only`, in both modes).

Only 127.0.0.1 is ever contacted: ``NO_GCE_CHECK=true`` stops google-auth probing the cloud
metadata server, clients use anonymous credentials, and ``GCSFS_EXPERIMENTAL_ZB_HNS_SUPPORT=false``
keeps gcsfs from a ~60 s gRPC probe of the emulator (gcsfs reads it at import, so this module
sets it at import too, before anything imports gcsfs).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from http import HTTPStatus
from pathlib import Path
from typing import Any, Literal

import pytest

os.environ.setdefault("GCSFS_EXPERIMENTAL_ZB_HNS_SUPPORT", "false")
os.environ.setdefault("NO_GCE_CHECK", "true")

HOST = "127.0.0.1"
START_TIMEOUT_S = 30.0
_ENV = {
    "STORAGE_EMULATOR_HOST": None,  # filled with the URL
    "NO_GCE_CHECK": "true",
    "GCSFS_EXPERIMENTAL_ZB_HNS_SUPPORT": "false",
}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((HOST, 0))
        return int(sock.getsockname()[1])


def _wait_ready(url: str, process: subprocess.Popen[bytes] | None = None) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process is not None and process.poll() is not None:
            raise RuntimeError(f"gcs emulator exited with code {process.returncode}")
        try:
            with urllib.request.urlopen(f"{url}/", timeout=1.0):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"gcs emulator did not answer at {url} within {START_TIMEOUT_S} s")


@contextmanager
def _environment(url: str) -> Iterator[None]:
    saved = {name: os.environ.get(name) for name in _ENV}
    os.environ.update({name: value or url for name, value in _ENV.items()})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _upload_name(request: Any) -> str | None:
    """The object name of an upload request: its ``name`` query, else its JSON metadata."""
    if "name" in request.query:
        return str(request.query["name"][0])
    data = request.data
    meta = data.get("meta", data) if isinstance(data, dict) else {}
    return meta.get("name") if isinstance(meta, dict) else None


def honour_create_only() -> None:
    """Answer an upload with ``ifGenerationMatch=0`` of an existing object by 412, as GCS does
    (checked when the upload starts: a simple upload, or a resumable one's first request)."""
    from gcp_storage_emulator import server
    from gcp_storage_emulator.exceptions import NotFound
    from gcp_storage_emulator.handlers import objects

    insert = objects.insert
    if getattr(insert, "honours_create_only", False):
        return

    def create_only_insert(request: Any, response: Any, storage: Any, *args: Any, **kw: Any):
        name = _upload_name(request)
        if request.query.get("ifGenerationMatch") == ["0"] and "upload_id" not in request.query:
            try:
                storage.get_file_obj(request.params["bucket_name"], name)
            except NotFound:
                pass
            else:
                response.status = HTTPStatus.PRECONDITION_FAILED
                return None
        return insert(request, response, storage, *args, **kw)

    create_only_insert.honours_create_only = True  # type: ignore[attr-defined]
    objects.insert = create_only_insert
    for _, handlers in server.HANDLERS:
        for method, handler in list(handlers.items()):
            if handler is insert:
                handlers[method] = create_only_insert


@contextmanager
def gcs_emulator(mode: Literal["thread", "process"] = "thread") -> Iterator[str]:
    """Run an in-memory emulator on a free 127.0.0.1 port; yields ``http://127.0.0.1:PORT``."""
    port = free_port()
    url = f"http://{HOST}:{port}"
    if mode == "thread":
        from gcp_storage_emulator.server import create_server

        honour_create_only()
        server = create_server(HOST, port, in_memory=True)
        server.start()
        try:
            with _environment(url):
                yield url
        finally:
            server.stop()
        return
    command = [sys.executable, str(Path(__file__).resolve()), str(port)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_ready(url, process)
        with _environment(url):
            yield url
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def storage_client(host: str):  # -> google.cloud.storage.Client
    """A google-cloud-storage client bound to the emulator with anonymous credentials."""
    from google.auth.credentials import AnonymousCredentials
    from google.cloud import storage

    return storage.Client(
        project="test", credentials=AnonymousCredentials(), client_options={"api_endpoint": host}
    )


def create_bucket(host: str, name: str) -> None:
    storage_client(host).create_bucket(name)


def upload_folder(host: str, local: str | Path, bucket: str, prefix: str = "") -> list[str]:
    """Upload every file under ``local`` to ``gs://bucket/prefix/...``; returns object names."""
    target = storage_client(host).bucket(bucket)
    names = []
    local = Path(local)
    for path in sorted(p for p in local.rglob("*") if p.is_file()):
        rel = path.relative_to(local).as_posix()
        name = f"{prefix.strip('/')}/{rel}" if prefix else rel
        target.blob(name).upload_from_filename(str(path))
        names.append(name)
    return names


@pytest.fixture
def gcs_host() -> Iterator[str]:
    """Pytest fixture: an emulator for one test, ``STORAGE_EMULATOR_HOST`` set meanwhile."""
    with gcs_emulator() as host:
        yield host


if __name__ == "__main__":  # the emulator of mode="process": python gcs_emulator.py PORT
    from gcp_storage_emulator.server import create_server

    honour_create_only()
    create_server(HOST, int(sys.argv[1]), in_memory=True).run()
