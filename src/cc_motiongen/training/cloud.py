"""Checkpoints in Google Cloud Storage: upload with the manifest last, resume from the bucket.

Cloud jobs lose their disk when they stop, so their checkpoints live in a bucket
(docs/cloud.md). The run folder is still written locally first (atomically, by
:mod:`cc_motiongen.checkpoint`); :class:`BucketMirror` then copies each finished folder to::

    gs://BUCKET/PREFIX/checkpoints/step-XXXXXXXX/   the checkpoint files, MANIFEST.json last
    gs://BUCKET/PREFIX/model/                       the exported model, MANIFEST.json last

A folder is replaced by deleting its manifest first, then its other objects, then uploading the
data files and, last, the manifest, so a reader that sees a manifest sees a complete folder, and
a prefix with data files but no manifest (an interrupted upload) is never resumed from. The
bucket is reached through :mod:`cc_motiongen.storage` (fsspec and gcsfs), which retries
transient errors (429, 5xx, connection resets, with backoff); uploads are create-only
(``ifGenerationMatch=0``), which makes those retries safe: a retry that finds the object its
own first try wrote goes on, an object of other content is another job writing to the prefix.
Permanent errors (a missing bucket, no permission) raise a
:class:`~cc_motiongen.errors.CheckpointError` naming the object. Resuming lists
``PREFIX/checkpoints/``, takes the newest step whose manifest exists and whose files have the
manifest's sizes and SHA-256 hashes, downloads it into the local run folder and continues from
it; a local checkpoint wins only when it is newer (see :meth:`BucketMirror.newest`).

With ``STORAGE_EMULATOR_HOST`` set (tests), the bucket is that endpoint, with anonymous
credentials; otherwise gcsfs finds credentials the usual way.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
from contextlib import AbstractContextManager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cc_motiongen.atomic import write_atomic
from cc_motiongen.checkpoint.folder import (
    KIND_CHECKPOINT,
    MANIFEST_NAME,
    LocalStorage,
    parse_manifest,
    read_manifest,
    staging_folder,
    verify_folder,
)
from cc_motiongen.checkpoint.training import CHECKPOINTS_DIR, step_folder_name
from cc_motiongen.config import CloudConfig
from cc_motiongen.errors import CheckpointError, ConfigError
from cc_motiongen.storage import WRITER_ROLE, create_file, failures, filesystem

log = logging.getLogger(__name__)

GS_SCHEME = "gs://"
CACHE_ENV = "XDG_CACHE_HOME"
RUNS_CACHE = ("cc_motiongen", "runs")  # local run folder of ``--out gs://...`` under the cache
_BUCKET_NAME = re.compile(r"^[a-z0-9][a-z0-9._-]{1,220}[a-z0-9]$")
_STEP_OBJECT = re.compile(rf"^{CHECKPOINTS_DIR}/step-(\d{{8}})/([^/]+)$")
Listing = dict[int, dict[str, int]]  # step -> {file name: size in bytes}


# ---------------------------------------------------------------- where a run lives


@dataclass(frozen=True)
class RunLocation:
    """The local run folder and, when configured, the bucket and prefix that mirror it."""

    local: Path
    bucket: str | None = None
    prefix: str = ""

    def object_name(self, rel: str) -> str:
        """The object name of ``rel`` (a path inside the run folder)."""
        return f"{self.prefix}/{rel}" if self.prefix else rel

    def url(self, rel: str = "") -> str:
        return f"{GS_SCHEME}{self.bucket}/{self.object_name(rel)}".rstrip("/")


def run_location(out: str | Path, cloud: CloudConfig) -> RunLocation:
    """Where ``--out`` and ``cloud.gcs_bucket`` / ``gcs_prefix`` put the run.

    ``--out gs://BUCKET/PREFIX`` names the bucket and prefix itself; the run folder is then a
    cache folder (``$XDG_CACHE_HOME/cc_motiongen/runs/BUCKET/PREFIX``, default ``~/.cache``).
    A local ``--out`` is mirrored to ``gs://cloud.gcs_bucket/cloud.gcs_prefix`` when a
    bucket is configured.
    """
    text = str(out)
    if not text.startswith(GS_SCHEME):
        bucket = cloud.gcs_bucket or None
        return _checked(RunLocation(Path(text), bucket, cloud.gcs_prefix.strip("/")))
    bucket, _, prefix = text[len(GS_SCHEME) :].partition("/")
    prefix = prefix.strip("/")
    chosen = cloud.model_fields_set
    for key, value, mine in (
        ("gcs_bucket", cloud.gcs_bucket, bucket),
        ("gcs_prefix", cloud.gcs_prefix, prefix),
    ):
        if key in chosen and value and value.strip("/") != mine:
            raise ConfigError(
                f"--out {text} and cloud.{key} disagree",
                key=f"cloud.{key}",
                expected=mine,
                found=value,
            )
    cache = Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache")
    local = cache.joinpath(*RUNS_CACHE, bucket, *prefix.split("/"))
    return _checked(RunLocation(local, bucket, prefix))


def _checked(location: RunLocation) -> RunLocation:
    bucket = location.bucket
    if bucket is not None and not _BUCKET_NAME.match(bucket):
        raise ConfigError(
            "not a bucket name (give the name alone, without gs:// or a path)",
            key="cloud.gcs_bucket",
            expected="3-222 characters of a-z 0-9 . _ -",
            found=bucket,
        )
    if any(part in ("", ".", "..") for part in location.prefix.split("/")) and location.prefix:
        raise ConfigError(
            "the bucket prefix has an empty, '.' or '..' segment",
            key="cloud.gcs_prefix",
            found=location.prefix,
        )
    return location


# ---------------------------------------------------------------- the mirror


class BucketMirror:
    """A :class:`~cc_motiongen.checkpoint.folder.CheckpointStorage` that also keeps folders in
    GCS."""

    def __init__(self, location: RunLocation, *, keep_last: int) -> None:
        if location.bucket is None:
            raise ValueError("BucketMirror needs a location with a bucket")
        self.location, self.keep_last = location, keep_last
        with self._failures("open the bucket", location.url()):
            self.fs, self.root = filesystem(location.url())  # root: "BUCKET/PREFIX"

    @property
    def url(self) -> str:
        """``gs://BUCKET/PREFIX/checkpoints``, for messages."""
        return self.location.url(CHECKPOINTS_DIR)

    # ------------------------------------------------------------ CheckpointStorage

    def commit(self, staging: Path, final: Path) -> None:
        """Commit locally (atomic rename), then upload the folder with its manifest last."""
        LocalStorage().commit(staging, final)
        rel = final.relative_to(self.location.local).as_posix()
        manifest = read_manifest(final)
        self._replace_remote(final, rel, manifest)
        if manifest["kind"] == KIND_CHECKPOINT:
            self._prune()

    def remove(self, final: Path) -> None:
        LocalStorage().remove(final)
        self._delete_remote(final.relative_to(self.location.local).as_posix())

    # ------------------------------------------------------------ resume

    def listing(self) -> Listing:
        """Every object under ``PREFIX/checkpoints/``, grouped by step (listed afresh)."""
        steps: Listing = {}
        for name, size in self._objects(CHECKPOINTS_DIR, "list checkpoints").items():
            match = _STEP_OBJECT.match(f"{CHECKPOINTS_DIR}/{name}")
            if match:
                steps.setdefault(int(match.group(1)), {})[match.group(2)] = size
        return steps

    def complete_steps(self, listing: Listing | None = None) -> list[int]:
        """Steps whose manifest was uploaded (the last object of a folder), newest first."""
        listing = self.listing() if listing is None else listing
        return sorted((s for s, files in listing.items() if MANIFEST_NAME in files), reverse=True)

    def newest(self, local: Path | None) -> Path | None:
        """The checkpoint to resume from: the bucket's newest valid one unless ``local`` is newer.

        At the same step the local folder is used when its manifest equals the bucket's (the
        same checkpoint: nothing to download), else the bucket's copy replaces it. A bucket
        folder without a manifest, with missing files or with wrong hashes is skipped (logged).
        """
        local_step = -1 if local is None else _step_of(local)
        listing = self.listing()
        for step in sorted(listing, reverse=True):
            if step < local_step:
                break
            if MANIFEST_NAME not in listing[step]:
                log.warning(
                    "ignoring %s: no manifest (an interrupted upload)", self._step_url(step)
                )
                continue
            if step == local_step and local is not None and self._same_manifest(local, step):
                return local
            fetched = self.fetch(step, listing[step])
            if fetched is not None:
                log.info("resuming from %s (downloaded to %s)", self._step_url(step), fetched)
                return fetched
        if local is not None:
            log.info("resuming from the local %s (newer than any valid one in the bucket)", local)
        return local

    def fetch(self, step: int, sizes: dict[str, int]) -> Path | None:
        """Download one checkpoint into the local run folder, verified; None when invalid."""
        rel = f"{CHECKPOINTS_DIR}/{step_folder_name(step)}"
        url = self.location.url(rel)
        manifest_bytes = self._download(rel, MANIFEST_NAME)
        if manifest_bytes is None:
            return None
        try:
            manifest = parse_manifest(manifest_bytes, f"{url}/{MANIFEST_NAME}", KIND_CHECKPOINT)
        except CheckpointError as exc:
            log.warning("ignoring %s: %s", url, exc)
            return None
        missing = [n for n, info in manifest["files"].items() if sizes.get(n) != info.get("bytes")]
        if missing:
            log.warning("ignoring %s: objects missing or of the wrong size: %s", url, missing)
            return None
        final = self.location.local / rel
        staging = staging_folder(final)
        for name in manifest["files"]:
            data = self._download(rel, name)
            write_atomic(staging / name, b"" if data is None else data)  # None: fails below
        write_atomic(staging / MANIFEST_NAME, manifest_bytes)
        try:
            verify_folder(staging, KIND_CHECKPOINT)
        except CheckpointError as exc:
            shutil.rmtree(staging, ignore_errors=True)
            log.warning("ignoring %s: %s", url, exc)
            return None
        LocalStorage().commit(staging, final)
        return final

    # ------------------------------------------------------------ objects

    def _step_url(self, step: int) -> str:
        return self.location.url(f"{CHECKPOINTS_DIR}/{step_folder_name(step)}")

    def _same_manifest(self, local: Path, step: int) -> bool:
        rel = f"{CHECKPOINTS_DIR}/{step_folder_name(step)}"
        return (local / MANIFEST_NAME).read_bytes() == self._download(rel, MANIFEST_NAME)

    def _path(self, rel: str) -> str:
        """The filesystem path of ``rel`` (a path inside the run folder)."""
        return f"{self.root}/{rel}"

    def _failures(self, action: str, url: str) -> AbstractContextManager[None]:
        return failures(action, url, CheckpointError, WRITER_ROLE)

    def _objects(self, rel: str, action: str) -> dict[str, int]:
        """``{name under rel/: size}`` of the objects below ``rel``, from the bucket itself."""
        prefix = self._path(rel) + "/"
        with self._failures(action, self.location.url(rel)):
            found = self.fs.find(prefix, detail=True)  # never from gcsfs's listing cache
        return {n[len(prefix) :]: int(i["size"]) for n, i in found.items() if n.startswith(prefix)}

    def _download(self, rel: str, name: str) -> bytes | None:
        """One object's bytes (retried by gcsfs); None if it is gone."""
        url = self.location.url(f"{rel}/{name}")
        with self._failures("download", url):
            try:
                return bytes(self.fs.cat_file(self._path(f"{rel}/{name}")))
            except FileNotFoundError:  # deleted since the listing (pruned): not one to take
                log.warning("%s vanished during the download", url)
                return None

    def _upload(self, rel: str, path: Path) -> None:
        """Create one object; retried on transient errors (safe: create only)."""
        url = self.location.url(f"{rel}/{path.name}")
        with self._failures("upload", url):
            try:
                create_file(self.fs, path, self._path(f"{rel}/{path.name}"))
            except FileExistsError as exc:
                raise CheckpointError(
                    "the object appeared with other content while uploading: another job "
                    "writes to this prefix (use one cloud.gcs_prefix per run)",
                    file=url,
                ) from exc

    def _replace_remote(self, final: Path, rel: str, manifest: dict[str, Any]) -> None:
        self._delete_remote(rel)
        for name in manifest["files"]:
            self._upload(rel, final / name)
        self._upload(rel, final / MANIFEST_NAME)  # last: the folder is complete from now on

    def _delete_remote(self, rel: str) -> None:
        """Delete a remote folder, manifest first (so it never looks complete meanwhile)."""
        names = sorted(self._objects(rel, "delete"), key=lambda n: n != MANIFEST_NAME)
        with self._failures("delete", self.location.url(rel)):
            for name in names:
                with suppress(FileNotFoundError):  # a retried delete that had already succeeded
                    self.fs.rm_file(self._path(f"{rel}/{name}"))

    def _prune(self) -> None:
        """Keep the newest ``keep_last`` complete checkpoints in the bucket; drop partial ones."""
        listing = self.listing()
        complete = self.complete_steps(listing)
        stale = complete[self.keep_last :] + [s for s in listing if s not in complete]
        for step in stale:
            self._delete_remote(f"{CHECKPOINTS_DIR}/{step_folder_name(step)}")


def _step_of(folder: Path) -> int:
    return int(folder.name.removeprefix("step-"))
