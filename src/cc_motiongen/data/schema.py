"""Strict models of ``metadata.json`` (docs/data.md).

A track folder holds one ``metadata.json``: the track id, optional musical attributes and the list
of phrases. Everything is validated once, here, before any array is read:

* ids match :data:`ID_PATTERN` (ASCII letters, digits, ``.``, ``_``, ``-``; never starting with a
  dot), so ``..``, ``/``, absolute paths, NUL and unicode look-alikes cannot name a file;
* numbers are finite (``NaN``/``Infinity`` are rejected even though Python's JSON accepts them),
  integers are integers (no ``true``, no ``4.0``), unknown keys are rejected, duplicate JSON keys
  are rejected;
* ``start_time < end_time``, ``duration`` equals ``end_time - start_time``, beat times are strictly
  increasing and inside the phrase, tempos lie in [:data:`MIN_TEMPO_BPM`, :data:`MAX_TEMPO_BPM`].

Every failure is a :class:`~cc_motiongen.errors.DataError` naming the file and the JSON path of
the bad value (``$.phrases[2].end_time``). What the metadata implies for timing lives here too: a
phrase's tempo (stated, else from its beat intervals) and the even beat grid of a phrase without
beat times.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
)

from cc_motiongen.errors import DataError

ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}", re.ASCII)
ID_PATTERN_TEXT = "^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$"
METADATA_NAME = "metadata.json"
MIN_TEMPO_BPM = 20.0
MAX_TEMPO_BPM = 400.0
MAX_TIME_S = 1e6  # ~11.5 days: anything longer is a unit error
MAX_FPS = 10_000.0
MAX_BEATS = 100_000
MAX_TEXT = 128
TIME_TOLERANCE_S = 1e-3  # rounding slack for beat bounds and duration == end - start


def is_valid_id(value: object) -> bool:
    """True when ``value`` is a string that may name a track or phrase file."""
    return isinstance(value, str) and ID_PATTERN.fullmatch(value) is not None


def _check_id(value: str) -> str:
    # fullmatch, not match: "$" would accept a trailing newline.
    if not is_valid_id(value):
        raise ValueError(f"id {value!r} does not match {ID_PATTERN_TEXT}")
    return value


Identifier = Annotated[str, AfterValidator(_check_id)]
Seconds = Annotated[float, Field(ge=0.0, le=MAX_TIME_S)]
Tempo = Annotated[float, Field(ge=MIN_TEMPO_BPM, le=MAX_TEMPO_BPM)]
Fps = Annotated[float, Field(gt=0.0, le=MAX_FPS)]
Text = Annotated[str, Field(min_length=1, max_length=MAX_TEXT)]


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)


class PhraseMetadata(_Strict):
    """One phrase entry: times in seconds within the track; beat times from the phrase start."""

    phrase_id: Identifier
    start_time: Seconds
    end_time: Seconds
    duration: Annotated[float, Field(gt=0.0, le=MAX_TIME_S)]
    num_bars: Annotated[int, Field(ge=0, le=MAX_BEATS)]
    tempo: Tempo | None = None
    beat_times: Annotated[list[float], Field(max_length=MAX_BEATS)] | None = None
    section: Text | None = None

    @field_validator("end_time")
    @classmethod
    def _end_after_start(cls, end: float, info: ValidationInfo) -> float:
        start = info.data.get("start_time")
        if start is not None and not end > start:
            raise ValueError(f"end_time ({end}) must be greater than start_time ({start})")
        return end

    @field_validator("duration")
    @classmethod
    def _duration_matches(cls, duration: float, info: ValidationInfo) -> float:
        start, end = info.data.get("start_time"), info.data.get("end_time")
        if (
            start is not None
            and end is not None
            and abs(duration - (end - start)) > (TIME_TOLERANCE_S)
        ):
            raise ValueError(
                f"duration ({duration}) must equal end_time - start_time ({end - start})"
            )
        return duration

    @field_validator("beat_times")
    @classmethod
    def _beats_inside(cls, beats: list[float] | None, info: ValidationInfo) -> list[float] | None:
        if beats is None:
            return beats
        for k in range(1, len(beats)):
            if not beats[k] > beats[k - 1]:
                raise ValueError(
                    f"beat_times must be strictly increasing: beat_times[{k}] = {beats[k]} "
                    f"follows beat_times[{k - 1}] = {beats[k - 1]}"
                )
        duration = info.data.get("duration")
        if beats and duration is not None:
            low, high = beats[0], beats[-1]
            if low < -TIME_TOLERANCE_S or high > duration + TIME_TOLERANCE_S:
                raise ValueError(
                    f"beat_times are seconds from the phrase start and must lie in "
                    f"[0, duration={duration}]; found [{low}, {high}]"
                )
        return beats


class TrackMetadata(_Strict):
    """The whole ``metadata.json`` of one track folder."""

    track_id: Identifier
    tempo: Tempo | None = None
    key: Text | None = None
    mode: Text | None = None
    style: Text | None = None
    audio_fps: Fps | None = None
    motion_fps: Fps | None = None
    phrases: list[PhraseMetadata]

    @field_validator("phrases")
    @classmethod
    def _unique_ids(cls, phrases: list[PhraseMetadata]) -> list[PhraseMetadata]:
        seen: dict[str, int] = {}
        for k, phrase in enumerate(phrases):
            if phrase.phrase_id in seen:
                raise ValueError(
                    f"phrase_id {phrase.phrase_id!r} appears at phrases[{seen[phrase.phrase_id]}]"
                    f" and phrases[{k}]"
                )
            seen[phrase.phrase_id] = k
        return phrases


def json_path(loc: tuple[int | str, ...]) -> str:
    """``("phrases", 2, "end_time")`` -> ``$.phrases[2].end_time``."""
    out = "$"
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


def _reject_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    doc: dict[str, Any] = {}
    for name, value in pairs:
        if name in doc:
            raise ValueError(f"duplicate key {name!r}")
        doc[name] = value
    return doc


def parse_json(raw: bytes, file: str | Path) -> Any:
    """Decode UTF-8 JSON; any syntax, encoding, nesting or duplicate-key problem is a DataError."""
    try:
        return json.loads(raw.decode("utf-8"), object_pairs_hook=_reject_duplicates)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise DataError(f"metadata is not valid UTF-8 JSON: {exc}", file=file) from exc


def validate_metadata(doc: Any, file: str | Path) -> TrackMetadata:
    """Validate a decoded document; the error names the file and the JSON path of the bad value."""
    if not isinstance(doc, dict):
        raise DataError(
            "metadata must be a JSON object",
            file=file,
            key="$",
            expected="object",
            found=type(doc).__name__,
        )
    try:
        return TrackMetadata.model_validate(doc, strict=True)
    except ValidationError as exc:
        first = exc.errors()[0]
        others = len(exc.errors()) - 1
        more = f" (and {others} more problem{'s' if others > 1 else ''})" if others else ""
        raise DataError(
            f"invalid metadata: {first['msg']}{more}",
            file=file,
            key=json_path(tuple(first["loc"])),
            expected=_expected(first),
            found=_short(first.get("input")),
        ) from exc


def parse_metadata(raw: bytes, file: str | Path) -> TrackMetadata:
    """Bytes of a ``metadata.json`` -> :class:`TrackMetadata` (or a DataError)."""
    return validate_metadata(parse_json(raw, file), file)


def _expected(error: Any) -> str | None:
    if error["type"] == "extra_forbidden":
        model = PhraseMetadata if "phrases" in error["loc"][:-1] else TrackMetadata
        return "one of " + ", ".join(model.model_fields)
    ctx = error.get("ctx") or {}
    return ", ".join(f"{k} {v}" for k, v in ctx.items() if k != "error") or None


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def phrase_tempo(stated: float | None, beats: np.ndarray | None) -> float | None:
    """Stated tempo, else one estimated from the median beat interval (when plausible)."""
    if stated is not None:
        return float(stated)
    if beats is None or beats.size < 2:
        return None
    estimate = 60.0 / float(np.median(np.diff(beats)))
    return estimate if MIN_TEMPO_BPM <= estimate <= MAX_TEMPO_BPM else None


def even_beat_grid(tempo: float | None, duration: float) -> np.ndarray:
    """Beats every ``60 / tempo`` seconds from the phrase start; empty without tempo."""
    if tempo is None:
        return np.zeros(0, dtype=np.float64)
    period = 60.0 / tempo
    return np.arange(0.0, duration - 1e-9, period, dtype=np.float64)
