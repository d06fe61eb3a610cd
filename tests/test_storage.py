"""The one storage module: filesystems of URLs, create-only uploads, the failure translation.

Against real filesystems: the local disk, fsspec's in-memory filesystem and the GCS emulator on
127.0.0.1 through gcsfs (which answers a create-only upload of an existing object with 412, as
GCS does). The translation is fed the exceptions the clients raise, built from their own
classes (imported in the tests, after ``gcs_emulator`` has switched off gcsfs's probe of the
emulator, which gcsfs reads when it is imported).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from cc_motiongen.errors import CheckpointError, DataError
from cc_motiongen.storage import (
    READER_ROLE,
    WRITER_ROLE,
    as_os_error,
    create_file,
    failures,
    file_version,
    filesystem,
    is_local,
    storage_options,
)
from gcs_emulator import create_bucket, gcs_emulator, storage_client

BUCKET = "store"


def _client_error(name: str, *args: object) -> Exception:
    """An exception of gcsfs (``HttpError``) or google-auth, as the client raises it."""
    from gcsfs.retry import HttpError
    from google.auth.exceptions import DefaultCredentialsError

    return {"HttpError": HttpError, "DefaultCredentialsError": DefaultCredentialsError}[name](*args)


def test_a_local_path_is_the_local_disk_resolved(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    fs, path = filesystem(str(tmp_path / "link") + "/")
    assert is_local(fs) and path == str((tmp_path / "real").resolve())
    fs.pipe_file(f"{path}/a.bin", b"abc")
    info = fs.info(f"{path}/a.bin")
    assert file_version(info).startswith("3:") and file_version(None) == "-"


def test_an_fsspec_url_of_another_protocol_is_its_filesystem() -> None:
    fs, path = filesystem("memory://bucket/prefix/")
    assert not is_local(fs) and path == "/bucket/prefix"
    fs.pipe_file(f"{path}/x", b"1")
    assert fs.cat_file(f"{path}/x") == b"1"


def test_a_missing_package_and_an_unknown_protocol_become_typed_errors() -> None:
    with (
        pytest.raises(DataError, match="cannot open the data root: .*s3fs") as missing,
        failures("open the data root", "s3://bucket/x", DataError),
    ):
        filesystem("s3://bucket/x")
    assert missing.value.file == "s3://bucket/x"
    with (
        pytest.raises(DataError, match="cannot open the data root: .*nosuchproto"),
        failures("open the data root", "nosuchproto://x", DataError),
    ):
        filesystem("nosuchproto://x")


def test_the_emulator_is_reached_anonymously(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STORAGE_EMULATOR_HOST", "127.0.0.1:9")
    assert storage_options("gs://b/p") == {"token": "anon", "endpoint_url": "http://127.0.0.1:9"}
    assert storage_options("/local/folder") == {}
    monkeypatch.delenv("STORAGE_EMULATOR_HOST")
    assert storage_options("gs://b/p") == {}


def test_create_file_creates_accepts_its_own_retry_and_refuses_other_content(
    tmp_path: Path,
) -> None:
    ours, other = tmp_path / "ours.bin", tmp_path / "other.bin"
    ours.write_bytes(os.urandom(1000))
    other.write_bytes(os.urandom(1000))  # the same size, other bytes
    with gcs_emulator() as host:
        create_bucket(host, BUCKET)
        fs, root = filesystem(f"gs://{BUCKET}/p")
        create_file(fs, ours, f"{root}/f.bin")
        create_file(fs, ours, f"{root}/f.bin")  # a retry whose first try had landed: done
        with pytest.raises(FileExistsError):
            create_file(fs, other, f"{root}/f.bin")
        blobs = {b.name: b.download_as_bytes() for b in storage_client(host).list_blobs(BUCKET)}
        assert blobs == {"p/f.bin": ours.read_bytes()}  # the refused upload changed nothing


def test_a_missing_bucket_is_not_found_and_names_the_url() -> None:
    with gcs_emulator():
        fs, root = filesystem("gs://no-such-bucket/p")
        with (
            pytest.raises(CheckpointError, match=r"cannot list: not found \(does the bucket"),
            failures("list", "gs://no-such-bucket/p", CheckpointError, WRITER_ROLE),
        ):
            fs.find(root, detail=True)


@pytest.mark.parametrize(
    ("raised", "kind"),
    [
        (FileNotFoundError("b/o"), FileNotFoundError),
        (FileExistsError("b/o"), FileExistsError),
        (OSError("Forbidden: b/o\nno access"), PermissionError),  # gcsfs's 403
        (("HttpError", {"code": 401, "message": "Unauthorized"}), PermissionError),
        (("HttpError", {"code": 403, "message": "denied"}), PermissionError),
        (("DefaultCredentialsError", "no credentials found"), PermissionError),
        (("HttpError", {"code": 503, "message": "unavailable"}), OSError),
        (ConnectionResetError("reset"), OSError),
        (ValueError("not storage"), None),
        (KeyError("not storage"), None),
    ],
)
def test_one_translation_of_a_storage_failure(
    raised: BaseException | tuple, kind: type | None
) -> None:
    if isinstance(raised, tuple):
        raised = _client_error(*raised)
    translated = as_os_error(raised)
    if kind is None:
        assert translated is None
        return
    specific = (FileNotFoundError, FileExistsError, PermissionError)
    assert isinstance(translated, kind)
    assert kind in specific or not isinstance(translated, specific)
    assert str(raised).split(",")[0].split("\n")[0] in str(translated)  # the client's words


def test_a_permission_failure_names_the_role_and_the_url() -> None:
    with (
        pytest.raises(CheckpointError) as write,
        failures("upload", "gs://b/run/x", CheckpointError, WRITER_ROLE),
    ):
        raise _client_error("HttpError", {"code": 403, "message": "denied"})
    assert "permission denied" in str(write.value) and WRITER_ROLE in str(write.value)
    assert write.value.file == "gs://b/run/x"
    with pytest.raises(DataError, match=READER_ROLE), failures("read", "gs://b/data", DataError):
        raise OSError("Forbidden: b/data")
    with pytest.raises(DataError) as local, failures("read", "/data/x", DataError):
        raise PermissionError("denied")
    assert "permission denied: denied" in str(local.value) and "role" not in str(local.value)
    with (
        pytest.raises(KeyError),
        failures("read", "/data/x", DataError),
    ):  # not a storage failure: it passes through unchanged
        raise KeyError("k")
