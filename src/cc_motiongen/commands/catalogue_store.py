"""Where a catalogue's songs come from and where their folders go: a local folder or a
``gs://`` prefix, both through :mod:`cc_motiongen.storage` (fsspec).

:func:`list_songs` lists the audio files of the source (by suffix, hidden files skipped, sorted
by name); :func:`local_song` gives a song as a local file (a ``gs://`` song is downloaded into a
temporary folder). :class:`Destination` holds ``OUT`` and answers three questions for the
catalogue: is a song's folder complete (:meth:`Destination.is_complete`), commit a finished
local staging folder (:meth:`Destination.commit`), and read / write a small file (the summary).

**Complete** means what it means for every folder written as a set (``manifest``, the
mechanism of checkpoints and generation folders): ``OUT/<stem>/MANIFEST.json``, the last file
written, parses as a generation folder's manifest and every file it lists (``best.npy``,
``candidates.npz``, ``result.json``) is in the folder with its size; and beside it, for the
views the manifest does not cover, result.json's ``"catalogue"`` record lists every other
file of the folder (``report.png``, ``report.html``) with its size and SHA-256, each in the
folder with that size. Locally the whole folder is staged as ``OUT/.tmp-<stem>`` and renamed
into place (``checkpoint.folder.LocalStorage``), so ``OUT/<stem>`` only ever appears whole; on
GCS, where there is no rename, a song's old objects are deleted manifest first, the files are
uploaded, result.json next to last and the manifest last. A folder without a manifest that
matches (an interrupted upload, a crash) or without the record (a plain ``generate`` folder)
is never done: it is generated again and replaced.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cc_motiongen.atomic import write_atomic
from cc_motiongen.checkpoint.folder import (
    RETIRED_PREFIX,
    STAGING_PREFIX,
    LocalStorage,
    file_entry,
    parse_json,
    staging_folder,
)
from cc_motiongen.data.synth_real import AUDIO_SUFFIXES
from cc_motiongen.errors import CCMGError, DataError
from cc_motiongen.manifest import MANIFEST_NAME, parse_manifest
from cc_motiongen.output.folder import (
    BEST_NAME,
    CANDIDATES_NAME,
    HTML_NAME,
    PNG_NAME,
    REQUIRED,
    RESULT_NAME,
    seal_generation,
    write_json,
)
from cc_motiongen.output.record import CatalogueRecord, FileRecord
from cc_motiongen.storage import GCS_PROTOCOLS, WRITER_ROLE, failures, filesystem, is_local

RECORD_KEY = "catalogue"  # result.json's record of a catalogue song, written last
DATA_FILES = (BEST_NAME, CANDIDATES_NAME, PNG_NAME, HTML_NAME)  # required in the record


def is_remote(root: str) -> bool:
    return root.startswith(GCS_PROTOCOLS)


def list_songs(source: str) -> list[str]:
    """The audio files directly in ``source`` (folder or ``gs://`` prefix), sorted by name."""
    with failures("list the audio folder", source, DataError):
        fs, root = filesystem(source)
        names = fs.ls(root, detail=False) if fs.isdir(root) else None
    if names is None:
        raise DataError("audio folder not found", file=source, expected="a folder or gs:// prefix")
    files = [str(n).rstrip("/") for n in names]
    songs = [n for n in files if n.lower().endswith(AUDIO_SUFFIXES) and _visible(n)]
    songs.sort(key=lambda n: n.rsplit("/", 1)[-1])
    if not songs:
        raise DataError("no audio files in the audio folder", file=source, expected=AUDIO_SUFFIXES)
    if is_remote(source):
        return [f"gs://{n}" for n in songs]  # gcsfs lists "bucket/prefix/name"
    return [_as_given(source, n) for n in songs]


def _visible(name: str) -> bool:
    return not name.rsplit("/", 1)[-1].startswith(".")


def _as_given(source: str, path: str) -> str:
    """A local song under the folder as the user gave it (result.json records this path)."""
    return str(Path(source) / Path(path).name)


def song_name(song: str) -> str:
    """The file name of a song (``a/b/Song.ogg`` -> ``Song.ogg``)."""
    return song.rstrip("/").rsplit("/", 1)[-1]


def song_stem(song: str) -> str:
    """The folder name of a song's output: its file name without the suffix."""
    return Path(song_name(song)).stem


@contextmanager
def local_song(song: str) -> Iterator[Path]:
    """``song`` as a local file: itself, or a ``gs://`` object downloaded for the block."""
    if not is_remote(song):
        yield Path(song)
        return
    with tempfile.TemporaryDirectory(prefix="ccmg-song-") as tmp:
        target = Path(tmp) / song_name(song)
        with failures("download the song", song, DataError):
            fs, path = filesystem(song)
            fs.get(path, str(target))
        yield target


def catalogue_record(folder: Path, song: str, source: str) -> CatalogueRecord:
    """The ``"catalogue"`` record of a finished folder: every other file's size and SHA-256."""
    sealed = (RESULT_NAME, MANIFEST_NAME)  # both rewritten after this record
    names = sorted(p.name for p in folder.iterdir() if p.is_file() and p.name not in sealed)
    files = {name: FileRecord(**file_entry((folder / name).read_bytes())) for name in names}
    return CatalogueRecord(song=song, source=source, files=files)


def seal(folder: Path, song: str, source: str) -> None:
    """Rewrite ``folder/result.json`` last, with the source and the record of the other files."""
    doc = parse_json((folder / RESULT_NAME).read_bytes(), folder / RESULT_NAME)
    doc["input"] = {**doc.get("input", {}), "audio": source}
    doc[RECORD_KEY] = asdict(catalogue_record(folder, song, source))
    write_json(folder / RESULT_NAME, doc)
    seal_generation(folder)  # the manifest over the rewritten result.json


def record_matches(result: bytes, sizes: dict[str, int], where: str) -> bool:
    """Whether ``result`` (result.json's bytes) lists every data file with the size found."""
    try:
        doc = parse_json(result, where)
    except CCMGError:
        return False
    record = doc.get(RECORD_KEY)
    files = record.get("files") if isinstance(record, dict) else None
    if not isinstance(files, dict) or set(DATA_FILES) - set(files):
        return False
    return all(
        isinstance(entry, dict) and sizes.get(name) == entry.get("bytes")
        for name, entry in files.items()
    )


def manifest_matches(data: bytes, sizes: dict[str, int], where: str) -> bool:
    """Whether ``data`` (MANIFEST.json's bytes) is a generation folder's manifest whose every
    file is found with its size (``sizes``)."""
    try:
        doc = parse_manifest(data, where, REQUIRED, DataError)
    except CCMGError:
        return False
    return all(sizes.get(name) == entry.get("bytes") for name, entry in doc["files"].items())


@dataclass
class Destination:
    """``OUT``: a local folder or a ``gs://`` prefix (through fsspec)."""

    root: str

    def __post_init__(self) -> None:
        self.remote = is_remote(self.root)
        with failures("open the output folder", self.root, DataError, WRITER_ROLE):
            self.fs, self.path = filesystem(self.root)
        if not is_local(self.fs) and not self.remote:
            raise DataError("--out is a local folder or gs://bucket/prefix", file=self.root)

    def url(self, rel: str = "") -> str:
        """Where ``rel`` is, as the user writes it (the summary's ``out``)."""
        if not self.remote:
            return str(Path(self.root) / rel) if rel else self.root
        base = self.root.rstrip("/")
        return f"{base}/{rel}" if rel else base

    def _at(self, rel: str) -> str:
        return f"{self.path}/{rel}"

    def sizes(self, stem: str) -> dict[str, int]:
        """``name -> bytes`` of the files directly in ``OUT/<stem>`` (empty when absent)."""
        try:
            entries = self.fs.ls(self._at(stem), detail=True, **self._fresh())
        except (FileNotFoundError, NotADirectoryError):
            return {}
        files = [e for e in entries if e.get("type") == "file"]
        return {str(e["name"]).rstrip("/").rsplit("/", 1)[-1]: int(e["size"]) for e in files}

    def _fresh(self) -> dict[str, Any]:
        return {"refresh": True} if self.remote else {}  # gcsfs caches listings

    def is_complete(self, stem: str) -> bool:
        """Whether ``OUT/<stem>`` is a finished song (see the module docstring): its manifest
        and its catalogue record both match the files found."""
        sizes = self.sizes(stem)
        if MANIFEST_NAME not in sizes or RESULT_NAME not in sizes:
            return False
        listed = self.read(f"{stem}/{MANIFEST_NAME}")
        if listed is None or not manifest_matches(
            listed, sizes, self.url(f"{stem}/{MANIFEST_NAME}")
        ):
            return False
        data = self.read(f"{stem}/{RESULT_NAME}")
        return data is not None and record_matches(data, sizes, self.url(f"{stem}/{RESULT_NAME}"))

    def read(self, rel: str) -> bytes | None:
        """The bytes of ``OUT/rel``, None when it is absent."""
        try:
            return bytes(self.fs.cat_file(self._at(rel)))
        except FileNotFoundError:
            return None

    def write(self, rel: str, data: bytes) -> None:
        """``OUT/rel`` written atomically (locally) or as one object (GCS)."""
        if self.remote:
            self.fs.pipe_file(self._at(rel), data)
        else:
            Path(self.path).mkdir(parents=True, exist_ok=True)
            write_atomic(Path(self.path) / rel, data)

    def remove(self, rel: str) -> None:
        if self.remote:
            self.fs.rm_file(self._at(rel))
        else:
            (Path(self.path) / rel).unlink(missing_ok=True)

    @contextmanager
    def staging(self, stem: str) -> Iterator[Path]:
        """An empty local folder to write a song into (``OUT/.tmp-<stem>`` locally, so the
        rename stays on one file system); removed afterwards if it was not committed."""
        if self.remote:
            with tempfile.TemporaryDirectory(prefix=f"ccmg-{stem}-") as tmp:
                yield Path(tmp) / stem
            return
        staging = staging_folder(Path(self.path) / stem)
        try:
            yield staging
        finally:
            shutil.rmtree(staging, ignore_errors=True)  # gone already once committed

    def discard_staging(self, stem: str) -> None:
        """Remove what a song's killed work left in ``OUT``: its staging folder ``.tmp-<stem>``
        and any folder staged or moved aside within it (``.tmp-.tmp-<stem>``, ``.old-<stem>``:
        the stem behind staging and retired prefixes). A bucket's staging is under the
        worker's scratch folder, removed with it."""
        if self.remote or not Path(self.path).is_dir():
            return
        prefixes = "|".join(re.escape(p) for p in (STAGING_PREFIX, RETIRED_PREFIX))
        left = re.compile(f"(?:{prefixes})+{re.escape(stem)}")
        for path in Path(self.path).iterdir():
            if path.is_dir() and left.fullmatch(path.name):
                shutil.rmtree(path, ignore_errors=True)

    def commit(self, staging: Path, stem: str) -> None:
        """Put a sealed staging folder in place as ``OUT/<stem>`` (on GCS: the manifest last,
        result.json just before it)."""
        if not self.remote:
            LocalStorage().commit(staging, Path(self.path) / stem)
            return
        target = self._at(stem)
        last = (RESULT_NAME, MANIFEST_NAME)
        if self.fs.exists(target):
            old = self.fs.find(target, **self._fresh())
            old.sort(
                key=lambda name: (
                    not name.endswith(f"/{MANIFEST_NAME}"),
                    not name.endswith(f"/{RESULT_NAME}"),
                )
            )
            for name in old:  # the manifest first: from then on the folder is not done
                self.fs.rm_file(name)
        names = sorted(p.name for p in staging.iterdir() if p.name not in last)
        for name in (*names, *last):  # the manifest last: then the folder is done
            self.fs.put_file(str(staging / name), f"{target}/{name}")
        self.fs.invalidate_cache(target)
