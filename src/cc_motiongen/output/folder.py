"""The generation folder: its format, written by :func:`write_generation`, read back by
:func:`load_generation`. The song loop's results and the report both meet
here, so this module sits below both and imports neither.

A generation folder ``OUT/`` holds:

* ``best.npy``: the returned motion, float32 ``(F, 25)`` at ``result.json["fps"]``;
* ``candidates.npz``: ``motion`` (float32 ``(K, F, 25)``, rank order; every candidate with
  ``--all``, else only the best), ``index``/``seed``/``passed``/``score`` of every candidate in
  rank order (``score`` NaN where not scored), and the condition series the report draws:
  ``rms``, ``onset_strength`` (audio frames), ``audio_fps``, ``beat_times``, ``bar_times``;
* ``result.json`` (its records and reader: ``output.record``): strict JSON: ``status`` and
  ``message`` (the verdict), ``metrics`` (exactly
  :data:`METRIC_NAMES`), the selected candidate, refinement before/after, the condition and
  sampling settings, per candidate its seed, checks, score components and both Beat Alignment
  Score directions, and for a song ``phrases``: per phrase what was drawn, what passed before
  refinement, whether it was refined, and its own metrics;
  ``body_beat`` (for the song and each phrase): the decoded body's Beat Alignment Score with
  its chance level (``results.BodyBeat``; null when the motion was not decoded);
* ``report.png`` / ``report.html``: the picture and a self-contained page (cc_motiongen.report);
* ``MANIFEST.json``, written after the three data files: the size and SHA-256 of each
  (``cc_motiongen.manifest``, the mechanism of checkpoint folders). :func:`load_generation`
  refuses a folder without one or whose data files differ from it, naming the file, and then
  checks what each file holds (shapes, dtypes, fps, the keys readers use).

The manifest covers the generation's data; the report files (and the demo's ``dance.bvh``,
``dance.mp4``) are views derived from that data, re-derivable at any time with
``cc-motiongen report``, so rewriting them never touches the manifest. A generation is written
into a staging folder and swapped in as a whole (:func:`staged_generation`): an earlier
generation folder at ``OUT`` is replaced, never mixed with, and the swap is announced.

``best.npy``, ``candidates.npz`` and ``result.json`` (but for its ``*_time_s`` values) are
byte-identical for the same model, input, options and seed: the npz is written with fixed zip
timestamps and JSON with a fixed key order, and no timing is stored anywhere else. The report
files show timings, so they are not.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import sys
import zipfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cc_motiongen import manifest
from cc_motiongen.atomic import write_atomic
from cc_motiongen.errors import ConfigError, DataError
from cc_motiongen.output.record import (
    GenerationInfo,
    InputRecord,
    ResultFile,
    read_result,
    result_file,
)
from cc_motiongen.paths import check_output_folder
from cc_motiongen.results import GenerationResult
from cc_motiongen.types import AudioCondition

RESULT_NAME = "result.json"
BEST_NAME = "best.npy"
CANDIDATES_NAME = "candidates.npz"
PNG_NAME = "report.png"
HTML_NAME = "report.html"
ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # the earliest zip timestamp: fixed, so bytes repeat
MANIFEST_NAME = manifest.MANIFEST_NAME
KIND_GENERATION = "generation"
DATA_NAMES = (BEST_NAME, CANDIDATES_NAME, RESULT_NAME)  # the files the manifest covers
REQUIRED = {KIND_GENERATION: DATA_NAMES}


# ---------------------------------------------------------------- strict, repeatable files


def jsonable(value: object) -> object:
    """Plain JSON types; non-finite floats become None (strict JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(float(value)) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def write_json(path: Path, doc: Mapping[str, object]) -> None:
    """Strict JSON (``allow_nan=False``), indented, keys in insertion order."""
    text = json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n"
    write_atomic(path, text.encode("utf-8"))


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An ``.npz`` archive (as ``np.savez``) with fixed timestamps, so equal arrays give equal
    bytes. ``np.savez`` stamps the current time into every zip entry."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_EPOCH)
            archive.writestr(info, npy_bytes(array))
    return buffer.getvalue()


def npy_bytes(array: np.ndarray) -> bytes:
    """The bytes of an ``.npy`` file (never pickled)."""
    entry = io.BytesIO()
    np.lib.format.write_array(entry, np.asarray(array), allow_pickle=False)
    return entry.getvalue()


# ---------------------------------------------------------------- the record of a generation


def result_record(
    result: GenerationResult, condition: AudioCondition, info: GenerationInfo | None = None
) -> dict[str, object]:
    """The whole result.json document (``output.record``: :class:`ResultFile`'s JSON)."""
    return result_file(result, condition, info).to_json()


def candidate_arrays(
    result: GenerationResult, condition: AudioCondition, store_all: bool
) -> dict[str, np.ndarray]:
    """The arrays of candidates.npz (see the module docstring)."""
    cands = result.candidates
    shown = cands if store_all else (result.best,)
    named = condition.named()
    scores = [np.nan if c.score is None else c.score.total for c in cands]
    return {
        "motion": np.stack([c.motion for c in shown]).astype(np.float32),
        "motion_index": np.array([c.index for c in shown], dtype=np.int64),
        "index": np.array([c.index for c in cands], dtype=np.int64),
        "seed": np.array([c.seed for c in cands], dtype=np.int64),
        "passed": np.array([c.sanity.passed for c in cands], dtype=bool),
        "score": np.array(scores, dtype=np.float64),
        "rms": np.asarray(named.rms, dtype=np.float32),
        "onset_strength": np.asarray(named.onset_strength, dtype=np.float32),
        "audio_fps": np.asarray(condition.fps, dtype=np.float64),
        "beat_times": np.asarray(condition.beat_times, dtype=np.float64),
        "bar_times": np.asarray(condition.bar_times, dtype=np.float64),
    }


def write_generation(
    out: str | Path,
    result: GenerationResult,
    condition: AudioCondition,
    *,
    store_all: bool = False,
    info: GenerationInfo | None = None,
) -> Path:
    """Write best.npy, candidates.npz, result.json and, last, MANIFEST.json into ``out``
    (created; a staging folder of :func:`staged_generation` when it replaces one); returns
    ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / BEST_NAME, npy_bytes(result.best.motion.astype(np.float32)))
    write_atomic(out / CANDIDATES_NAME, npz_bytes(candidate_arrays(result, condition, store_all)))
    write_json(out / RESULT_NAME, result_record(result, condition, info))
    return seal_generation(out)


def seal_generation(out: str | Path) -> Path:
    """Write ``out``'s MANIFEST.json over its data files as they are now (after
    :func:`write_generation`, or after a writer that rewrote result.json, as the catalogue's)."""
    out = Path(out)
    files = {name: manifest.file_entry((out / name).read_bytes()) for name in DATA_NAMES}
    manifest.write_manifest_file(out, manifest.manifest_doc(KIND_GENERATION, files))
    return out


def check_generation_target(out: str | Path, key: str = "--out") -> Path:
    """``out`` as the place of a new generation folder, checked before any work: a writable
    folder path that is absent, empty or an earlier generation folder (never a folder of
    other files, which the swap would delete), returned absolute (``--out .`` names the
    current folder, which has a parent to stage beside)."""
    out = Path(os.path.abspath(check_output_folder(out, key)))
    if not out.name or (out.exists() and Path.cwd().resolve().is_relative_to(out.resolve())):
        raise ConfigError(
            "a generation folder is replaced whole: not the root, nor the folder a command runs in",
            file=out,
            key=key,
            expected="a named folder outside the current one",
            found=f"the current folder is {Path.cwd()}",
        )
    if out.is_dir() and any(out.iterdir()) and not _is_generation(out):
        raise ConfigError(
            "the output folder holds other files; a generation replaces its folder as a whole",
            file=out,
            key=key,
            expected=f"an absent or empty folder, or an earlier generation folder "
            f"({manifest.MANIFEST_NAME} or {RESULT_NAME})",
            found=", ".join(sorted(p.name for p in out.iterdir())[:5]),
        )
    return out


def _is_generation(folder: Path) -> bool:
    return any((folder / name).is_file() for name in (MANIFEST_NAME, RESULT_NAME))


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@contextmanager
def staged_generation(out: str | Path, note: Callable[[str], None] = _to_stderr) -> Iterator[Path]:
    """A fresh staging folder ``.tmp-<name>`` beside ``out`` to write a generation into; on
    a clean exit it replaces ``out`` as a whole (``note`` says so when there was one); on an
    error it is removed and ``out`` is untouched."""
    final = check_generation_target(out)
    earlier = final.is_dir() and _is_generation(final)
    staging = manifest.staging_folder(final)
    try:
        yield staging
        manifest.commit_folder(staging, final)
        if earlier:
            note(f"note: replaced the earlier generation folder {final} as a whole")
    finally:
        shutil.rmtree(staging, ignore_errors=True)  # gone already once committed


# ---------------------------------------------------------------- reading a generation back


@dataclass(frozen=True)
class ReportData:
    """A generation folder read back: result.json as its record (``output.record``), the
    returned motion and candidates.npz's arrays."""

    result: ResultFile
    best: np.ndarray  # (F, 25)
    arrays: dict[str, np.ndarray]

    @property
    def fps(self) -> float:
        return self.result.fps

    @property
    def input(self) -> InputRecord:
        return self.result.input


def load_generation(out: str | Path) -> ReportData:
    """Read result.json, best.npy and candidates.npz of a generation folder, after checking
    them against its manifest; every damage is a DataError naming the file."""
    out = Path(out)
    if not (out.is_dir() and _is_generation(out)):
        found = (
            "a file" if out.is_file() else "a folder without them" if out.exists() else "nothing"
        )
        raise DataError(
            "not a generation folder (run `cc-motiongen generate` first)",
            file=out,
            expected=f"a folder with {MANIFEST_NAME} and {', '.join(DATA_NAMES)}",
            found=found,
        )
    manifest.verify_folder(out, REQUIRED, DataError)
    result = read_result(out / RESULT_NAME)
    best = _motion(_npy(out / BEST_NAME), out / BEST_NAME, result.frames)
    return ReportData(result=result, best=best, arrays=_npz(out / CANDIDATES_NAME))


def _npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise DataError(
            f"cannot read the array: {exc}", file=path, expected="a .npy file (never pickled)"
        ) from exc


def _motion(best: np.ndarray, path: Path, frames: int) -> np.ndarray:
    """best.npy as a float ``(F, 25)`` array of the frames result.json states."""
    if best.ndim != 2 or best.shape[1] != 25 or not np.issubdtype(best.dtype, np.floating):
        raise DataError(
            "best.npy must be a float array (F, 25)",
            file=path,
            expected="(F, 25) float",
            found=f"{best.shape} {best.dtype}",
        )
    if frames != best.shape[0]:
        raise DataError(
            "best.npy's frames differ from result.json's",
            file=path,
            key="frames",
            expected=frames,
            found=best.shape[0],
        )
    return best


def _npz(path: Path) -> dict[str, np.ndarray]:
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ValueError(f"it holds one {type(loaded).__name__}, not named arrays")
        with loaded as npz:
            return {key: npz[key] for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise DataError(
            f"cannot read the archive: {exc}", file=path, expected="an .npz archive (never pickled)"
        ) from exc
