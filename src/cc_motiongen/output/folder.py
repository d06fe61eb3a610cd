"""The generation folder: its format, written by :func:`write_generation`, read back by
:func:`load_generation`. The song loop's results and the report both meet
here, so this module sits below both and imports neither.

A generation folder ``OUT/`` holds:

* ``best.npy``: the returned motion, float32 ``(F, 25)`` at ``result.json["fps"]``;
* ``candidates.npz``: ``motion`` (float32 ``(K, F, 25)``, rank order; every candidate with
  ``--all``, else only the best), ``index``/``seed``/``passed``/``score`` of every candidate in
  rank order (``score`` NaN where not scored), and the condition series the report draws:
  ``rms``, ``onset_strength`` (audio frames), ``audio_fps``, ``beat_times``, ``bar_times``;
* ``result.json``: strict JSON: ``status`` and ``message`` (the verdict), ``metrics`` (exactly
  :data:`METRIC_NAMES`), the selected candidate, refinement before/after, the condition and
  sampling settings, per candidate its seed, checks, score components and both Beat Alignment
  Score directions, and for a song ``phrases``: per phrase what was drawn, what passed before
  refinement, whether it was refined, and its own metrics (:func:`phrase_records`);
* ``report.png`` / ``report.html``: the picture and a self-contained page (cc_motiongen.report).

``best.npy``, ``candidates.npz`` and ``result.json`` (but for its ``*_time_s`` values) are
byte-identical for the same model, input, options and seed: the npz is written with fixed zip
timestamps and JSON with a fixed key order, and no timing is stored anywhere else. The report
files show timings, so they are not.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from cc_motiongen.atomic import write_atomic
from cc_motiongen.errors import DataError
from cc_motiongen.results import GenerationMetrics, GenerationResult, SongPhrase
from cc_motiongen.types import AudioCondition, Candidate

RESULT_NAME = "result.json"
BEST_NAME = "best.npy"
CANDIDATES_NAME = "candidates.npz"
PNG_NAME = "report.png"
HTML_NAME = "report.html"
SCHEMA_VERSION = 1
ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # the earliest zip timestamp: fixed, so bytes repeat
METRIC_NAMES: tuple[str, ...] = tuple(f.name for f in fields(GenerationMetrics))


# ---------------------------------------------------------------- strict, repeatable files


def jsonable(value: Any) -> Any:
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
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def write_json(path: Path, doc: dict[str, Any]) -> None:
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


def metrics_record(metrics: GenerationMetrics) -> dict[str, Any]:
    """``metrics`` of result.json: exactly :data:`METRIC_NAMES`, in that order."""
    return {name: getattr(metrics, name) for name in METRIC_NAMES}


def candidate_record(rank: int, candidate: Candidate) -> dict[str, Any]:
    """One candidate of result.json: seed, every check, score components, BAS both ways."""
    score = candidate.score
    return {
        "rank": rank,
        "index": candidate.index,
        "seed": candidate.seed,
        "passed": candidate.sanity.passed,
        "failed_checks": list(candidate.sanity.failed),
        "checks": [asdict(check) for check in candidate.sanity.checks],
        "score": None if score is None else asdict(score),
        "beat_alignment": (
            None if candidate.beat_alignment is None else asdict(candidate.beat_alignment)
        ),
    }


def phrase_record(phrase: SongPhrase) -> dict[str, Any]:
    """One phrase of a song: its span, what it drew, what passed before refinement, whether
    the returned motion over its frames was refined, its own refinement and metrics."""
    result, metrics = phrase.result, phrase.result.metrics
    refinement = result.refinement
    return {
        "index": phrase.index,
        "kind": phrase.kind,
        "start_time": phrase.start_time,
        "end_time": phrase.end_time,
        "start_frame": phrase.start_frame,
        "end_frame": phrase.end_frame,
        "selected_seed": result.best.seed,
        "selected_passed": result.best.sanity.passed,
        "drawn": metrics.num_samples,
        "raw_passed": metrics.raw_passed,
        "raw_pass_rate": metrics.sanity_pass_rate,
        "refined": phrase.refined,
        "refinement": None if refinement is None else asdict(refinement),
        "metrics": metrics_record(metrics),
    }


def beat_record(result: GenerationResult) -> dict[str, Any] | None:
    """The input's beat confidence, its level, and what is unreliable without a steady beat."""
    beat = result.beat
    if beat is None:
        return None
    return {
        "confidence": beat.confidence,
        "level": beat.level,
        "steady": beat.steady,
        "unreliable": list(beat.unreliable),
    }


def phrase_records(result: GenerationResult) -> list[dict[str, Any]]:
    """The ``phrases`` list of result.json (empty for one phrase)."""
    return [phrase_record(p) for p in result.phrases]


def result_record(
    result: GenerationResult, condition: AudioCondition, info: dict[str, Any]
) -> dict[str, Any]:
    """The whole result.json document; ``info`` adds caller facts (input, model, sampling)."""
    best, song = result.best, bool(result.phrases)
    song_score = best.score.total if best.score is not None else None
    return {
        "schema_version": SCHEMA_VERSION,
        "status": result.verdict.status,
        "message": result.verdict.message,
        "fps": result.fps,
        "frames": int(best.motion.shape[0]),
        "selected": {
            "index": best.index,
            "seed": best.seed,
            "passed": best.sanity.passed,
            "refined": result.refined,
        },
        "metrics": metrics_record(result.metrics),
        "refinement": None if result.refinement is None else asdict(result.refinement),
        "details": {"song_score": song_score, "song_schedule": result.schedule} if song else {},
        "beat": beat_record(result),
        "condition": {
            "audio_fps": condition.fps,
            "duration_s": condition.duration,
            "tempo": condition.tempo,
            "num_beats": int(np.asarray(condition.beat_times).size),
            "num_bars": int(np.asarray(condition.bar_times).size),
        },
        **info,
        **({"phrases": phrase_records(result)} if song else {}),
        "candidates": [candidate_record(r, c) for r, c in enumerate(result.candidates)],
    }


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
    info: dict[str, Any] | None = None,
) -> Path:
    """Write best.npy, candidates.npz and result.json into ``out`` (created); returns ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / BEST_NAME, npy_bytes(result.best.motion.astype(np.float32)))
    write_atomic(out / CANDIDATES_NAME, npz_bytes(candidate_arrays(result, condition, store_all)))
    write_json(out / RESULT_NAME, result_record(result, condition, info or {}))
    return out


# ---------------------------------------------------------------- reading a generation back


@dataclass(frozen=True)
class ReportData:
    """What the report draws, read back from a generation folder."""

    result: dict[str, Any]
    best: np.ndarray  # (F, 25)
    arrays: dict[str, np.ndarray]

    @property
    def fps(self) -> float:
        return float(self.result["fps"])


def load_generation(out: str | Path) -> ReportData:
    """Read result.json, best.npy and candidates.npz of a generation folder."""
    out = Path(out)
    for name in (RESULT_NAME, BEST_NAME, CANDIDATES_NAME):
        if not (out / name).is_file():
            raise DataError(
                "not a generation folder (run `cc-motiongen generate` first)",
                file=out / name,
                expected=f"{RESULT_NAME}, {BEST_NAME}, {CANDIDATES_NAME}",
            )
    try:
        result = json.loads((out / RESULT_NAME).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataError(f"result.json is not valid JSON: {exc}", file=out / RESULT_NAME) from exc
    best = np.load(out / BEST_NAME, allow_pickle=False)
    with np.load(out / CANDIDATES_NAME, allow_pickle=False) as npz:
        arrays = {key: npz[key] for key in npz.files}
    return ReportData(result=result, best=best, arrays=arrays)
