"""Inputs and outputs of ``cc-motiongen generate`` (paper 11.2, 11.6, 14.3).

Inputs: :func:`resolve_model` (the one place a bundled default model will plug in),
:func:`condition_from_features` (a stored ``PHRASE.audio.npz`` with its track's metadata) and
:func:`condition_from_audio` (an audio file analysed in memory: the whole file when short, else
its first full phrase; phrase-by-phrase songs come with ``generate_song``).

Outputs: the generation folder, written by :func:`write_generation` and read back by
:func:`load_generation` (the report re-renders from it).

A generation folder ``OUT/`` holds:

* ``best.npy``: the returned motion, float32 ``(F, 25)`` at ``result.json["fps"]``;
* ``candidates.npz``: ``motion`` (float32 ``(K, F, 25)``, rank order; every candidate with
  ``--all``, else only the best), ``index``/``seed``/``passed``/``score`` of every candidate in
  rank order (``score`` NaN where not scored), and the condition series the report draws:
  ``rms``, ``onset_strength`` (audio frames), ``audio_fps``, ``beat_times``, ``bar_times``;
* ``result.json``: strict JSON: ``metrics`` (exactly the GenerationMetrics names), the selected
  candidate, refinement before/after, the condition and sampling settings, and per candidate its
  seed, checks, score components and both Beat Alignment Score directions;
* ``report.png`` / ``report.html``: the picture and a self-contained page (image inlined).

``best.npy``, ``candidates.npz`` and ``result.json`` (but for its ``*_time_s`` metrics) are
byte-identical for the same model, input, options and seed: the npz is written with fixed zip
timestamps and JSON with a fixed key order, and no timing is stored anywhere else. The report
files show timings, so they are not.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from cc_motiongen.atomic import write_atomic
from cc_motiongen.config import SamplingConfig, Settings
from cc_motiongen.device import resolve_device
from cc_motiongen.errors import CheckpointError, ConfigError, DataError
from cc_motiongen.types import AudioCondition, Candidate, GenerationResult

RESULT_NAME = "result.json"
BEST_NAME = "best.npy"
CANDIDATES_NAME = "candidates.npz"
PNG_NAME = "report.png"
HTML_NAME = "report.html"
SCHEMA_VERSION = 1
ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # the earliest zip timestamp: fixed, so bytes repeat
METRIC_NAMES: tuple[str, ...] = (
    "num_samples",
    "sanity_pass_rate",
    "selected_passed",
    "diffusion_time_s",
    "validation_time_s",
    "refinement_time_s",
    "total_time_s",
    "best_score",
    "mean_score",
)


BUNDLED_MODEL = Path(__file__).resolve().parents[1] / "assets" / "model"
MIN_FRAMES = 16  # the shortest phrase generated (as inference.sampler.MIN_FRAMES)
SINGLE_CONDITION_MAX_S = 30.0  # longer audio files are cut to their first full phrase


# ---------------------------------------------------------------- inputs


def resolve_model(path: str | Path | None) -> Path:
    """The model folder to load: an exported ``RUN/model/``, a checkpoint or a run folder.

    ``None`` means the bundled model shipped inside the package (``cc_motiongen/assets/model``);
    when that is absent (a source tree without it) the error says what to pass.
    """
    if path is None and BUNDLED_MODEL.is_dir():
        return BUNDLED_MODEL
    if path is None:
        raise ConfigError(
            "no model given and no bundled model is installed yet: pass --model with an "
            "exported model folder (RUN/model/) or a run folder (train one with "
            "`cc-motiongen train`)",
            key="--model",
        )
    folder = Path(path)
    if not folder.is_dir():
        raise CheckpointError("model folder not found", file=folder, expected="a directory")
    return folder


def condition_from_features(path: str | Path, settings: Settings) -> tuple[AudioCondition, float]:
    """The condition of a stored phrase ``ROOT/TRACK/PHRASE.audio.npz`` and its duration (s).

    The phrase is read through the data layer (strict checks, beat times from the file or the
    track's metadata.json, an even grid from the tempo otherwise).
    """
    from cc_motiongen.data.loader import AUDIO_SUFFIX, PhraseLoader, PhraseRef

    path = Path(path)
    if not path.is_file() or not path.name.endswith(AUDIO_SUFFIX):
        raise DataError(
            "features file not found", file=path, expected=f"ROOT/TRACK/*{AUDIO_SUFFIX}"
        )
    ref = PhraseRef(path.parent.name, path.name[: -len(AUDIO_SUFFIX)])
    loader = PhraseLoader(path.parent.parent, settings.audio, settings.data, settings.motion)
    if ref not in loader.refs:
        raise DataError(
            "phrase is not listed in its track's metadata.json",
            file=path.parent / "metadata.json",
            key=ref.phrase_id,
        )
    phrase = loader.load(loader.refs.index(ref))
    return phrase.to_condition(), phrase.duration


def condition_from_audio(path: str | Path, settings: Settings) -> tuple[AudioCondition, float]:
    """Analyse an audio file in memory; the whole file when short, else its first phrase."""
    from cc_motiongen.data.features import analyze_audio, slice_features

    analysis = analyze_audio(path, settings.audio)
    start, end = 0.0, analysis.duration
    beats = analysis.beat_times
    full = [p for p in analysis.phrases if p.kind == "phrase"]
    if analysis.duration > SINGLE_CONDITION_MAX_S and full:
        start, end = full[0].start_time, full[0].end_time
    features = slice_features(analysis.features, start, end)
    inside = (beats >= start) & (beats < end)
    bars = analysis.bar_times
    condition = AudioCondition(
        features=features.stack(),
        fps=features.fps,
        tempo=float(analysis.tempo),
        beat_times=beats[inside] - start,
        bar_times=bars[(bars >= start) & (bars < end)] - start,
    )
    return condition, end - start


def frames_for(duration_s: float, fps: float) -> int:
    """Motion frames of a phrase: its duration at the motion frame rate (at least 16)."""
    return max(round(duration_s * fps), MIN_FRAMES)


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
            entry = io.BytesIO()
            np.lib.format.write_array(entry, np.asarray(array), allow_pickle=False)
            archive.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_EPOCH), entry.getvalue())
    return buffer.getvalue()


def npy_bytes(array: np.ndarray) -> bytes:
    entry = io.BytesIO()
    np.lib.format.write_array(entry, np.asarray(array), allow_pickle=False)
    return entry.getvalue()


# ---------------------------------------------------------------- the record of a generation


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


def result_record(
    result: GenerationResult, condition: AudioCondition, info: dict[str, Any]
) -> dict[str, Any]:
    """The whole result.json document; ``info`` adds caller facts (input, model, sampling)."""
    metrics = result.metrics
    extra = dict(metrics.extra)
    return {
        "schema_version": SCHEMA_VERSION,
        "status": extra.pop("status", "ok"),
        "message": extra.pop("message", ""),
        "fps": result.fps,
        "frames": int(result.best.motion.shape[0]),
        "selected": {
            "index": result.best.index,
            "seed": result.best.seed,
            "passed": result.best.sanity.passed,
            "refined": bool(extra.get("refinement", {}).get("accepted", False)),
        },
        "metrics": {name: getattr(metrics, name) for name in METRIC_NAMES},
        "refinement": extra.pop("refinement", None),
        "details": extra,
        "condition": {
            "audio_fps": condition.fps,
            "duration_s": condition.duration,
            "tempo": condition.tempo,
            "num_beats": int(np.asarray(condition.beat_times).size),
            "num_bars": int(np.asarray(condition.bar_times).size),
        },
        **info,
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
        "audio_fps": np.float64(condition.fps),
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


# ---------------------------------------------------------------- the generate command


def sampling_with(base: SamplingConfig, **overrides: Any) -> SamplingConfig:
    """``base`` with the given (non-None) fields replaced, validated like the config file."""
    update = {k: v for k, v in overrides.items() if v is not None}
    try:
        return SamplingConfig(**{**base.model_dump(), **update})
    except ValidationError as exc:
        key = ".".join(str(p) for p in exc.errors()[0]["loc"])
        raise ConfigError(f"invalid sampling option: {exc.errors()[0]['msg']}", key=key) from exc


def generate_to_folder(
    out: str | Path,
    settings: Settings,
    *,
    model: str | Path | None,
    features: str | Path | None = None,
    audio: str | Path | None = None,
    store_all: bool = False,
    **overrides: Any,
) -> GenerationResult:
    """``cc-motiongen generate``: load the model and the condition, sample one phrase, write the
    generation folder and its report. ``overrides`` are SamplingConfig fields (None = config)."""
    if (features is None) == (audio is None):
        raise ConfigError("give exactly one of --features PHRASE.audio.npz or --audio FILE")
    folder = resolve_model(model)  # before the heavy imports: a usage error answers at once
    from cc_motiongen.checkpoint.exported import load_model
    from cc_motiongen.inference.sampler import SpeculativeSampler
    from cc_motiongen.report import render_report

    loaded = load_model(folder, device=resolve_device(settings.device))
    refine = overrides.pop("refine", None)
    if refine is not None:  # --refine/--no-refine
        settings = settings.model_copy(
            update={"refine": settings.refine.model_copy(update={"enabled": refine})}
        )
    # return_all: the record lists every candidate; store_all decides which motions are kept
    sampling = sampling_with(settings.sampling, **overrides, return_all=True)
    sampler = SpeculativeSampler.from_model(loaded, settings)
    phrases: list[dict[str, Any]] | None = None
    if features is not None:
        condition, duration = condition_from_features(features, settings)
        result = sampler.generate(condition, frames_for(duration, sampler.fps), sampling)
    else:
        from cc_motiongen.data.features import analyze_audio
        from cc_motiongen.inference.song import generate_song, phrase_records

        song = generate_song(sampler, analyze_audio(audio, settings.audio), sampling, progress=True)
        result, condition, phrases = song.result, song.condition, phrase_records(song)
    info: dict[str, Any] = {
        "input": {"features": _text(features), "audio": _text(audio)},
        "model": {"path": str(loaded.source or model), "step": loaded.step},
        "sampling": sampling.model_dump(),
        "refine": settings.refine.model_dump(),
        "sanity": settings.sanity.model_dump(),
        "musicality": settings.musicality.model_dump(),
    }
    if phrases is not None:
        info["phrases"] = phrases
    write_generation(out, result, condition, store_all=store_all, info=info)
    render_report(out)
    return result


def _text(path: str | Path | None) -> str | None:
    return None if path is None else str(path)
