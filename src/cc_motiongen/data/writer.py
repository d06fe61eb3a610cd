"""Writer of the on-disk phrase format (docs/data.md).

``<root>/<track_id>/metadata.json`` plus, per phrase, ``<phrase_id>.audio.npz`` (the named audio
features and the phrase's beat times, seconds from the phrase start) and, when the phrase has
motion, ``<phrase_id>.motion.npy`` (float32 ``(F, 25)``). Every file is written to a temporary
name in the same folder and renamed, so a reader never sees half a file; metadata.json is
written last, so a track folder without it is simply not a track yet.
"""

from __future__ import annotations

import io
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cc_motiongen.atomic import write_atomic
from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import AUDIO_FIELDS, AudioFeatures, MotionDim, TimeSpan

ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}", re.ASCII)  # used with fullmatch
METADATA_NAME = "metadata.json"
AUDIO_SUFFIX = ".audio.npz"
MOTION_SUFFIX = ".motion.npy"
TIME_DECIMALS = 6  # microsecond precision in metadata.json


@dataclass(frozen=True)
class PhraseRecord(TimeSpan):
    """One phrase to write: timing (seconds in the track), audio features, optional motion.

    ``beat_times`` are seconds from the phrase start; ``motion`` is ``(F, 25)`` or None for an
    inference-only phrase; ``audio`` None writes a motion-only phrase (no ``.audio.npz``; the
    loader cannot train on it: ``encode-bvh`` without ``--audio`` writes these).
    """

    phrase_id: str
    start_time: float
    end_time: float
    num_bars: int
    audio: AudioFeatures | None
    motion: np.ndarray | None
    beat_times: np.ndarray | None
    tempo: float | None = None
    section: str | None = None


def check_id(value: str, key: str) -> str:
    """Refuse ids that could leave the root or break file names."""
    if not isinstance(value, str) or ID_PATTERN.fullmatch(value) is None:
        raise DataError("invalid id", key=key, expected=ID_PATTERN.pattern, found=repr(value))
    return value


def _check_phrase(phrase: PhraseRecord) -> None:
    key = phrase.phrase_id
    if not (math.isfinite(phrase.start_time) and math.isfinite(phrase.end_time)):
        raise DataError("phrase times must be finite", key=key)
    if not 0.0 <= phrase.start_time < phrase.end_time:
        raise DataError(
            "phrase times must satisfy 0 <= start_time < end_time",
            key=key,
            found=(phrase.start_time, phrase.end_time),
        )
    if phrase.num_bars < 0:
        raise DataError("num_bars must be >= 0", key=key, found=phrase.num_bars)
    if phrase.audio is not None:
        phrase.audio.stack()  # validates dtypes, equal lengths and finiteness
    elif phrase.motion is None:
        raise DataError("a phrase needs audio, motion or both", key=key)
    if phrase.motion is not None:
        motion = np.asarray(phrase.motion)
        if motion.ndim != 2 or motion.shape[1] != MotionDim.CHANNELS:
            raise ShapeError(
                "motion must be (F, 25)",
                key=key,
                expected=f"(F, {MotionDim.CHANNELS})",
                found=motion.shape,
            )
        if not np.isfinite(motion).all():
            raise DataError("motion has non-finite values", key=key)
    if phrase.beat_times is not None:
        beats = np.asarray(phrase.beat_times, dtype=np.float64)
        if beats.ndim != 1 or not np.isfinite(beats).all():
            raise DataError("beat_times must be a finite 1-D array", key=key, found=beats.shape)
        if beats.size > 1 and np.any(np.diff(beats) <= 0):
            raise DataError("beat_times must be strictly increasing", key=key)
        slack = 10.0**-TIME_DECIMALS
        if beats.size and (beats[0] < -slack or beats[-1] > phrase.duration + slack):
            raise DataError(
                "beat_times are seconds from the phrase start and must lie in [0, duration]",
                key=key,
                expected=f"[0, {phrase.duration}]",
                found=(beats[0], beats[-1]),
            )


def _encoded(write: Callable[[io.BytesIO], None]) -> bytes:
    """The bytes ``write(file_object)`` produces (np.save / np.savez), for write_atomic."""
    buffer = io.BytesIO()
    write(buffer)
    return buffer.getvalue()


def _audio_arrays(audio: AudioFeatures, phrase: PhraseRecord) -> dict[str, np.ndarray]:
    arrays = {name: np.asarray(getattr(audio, name), dtype=np.float32) for name in AUDIO_FIELDS}
    if audio.zcr is not None:
        arrays["zcr"] = np.asarray(audio.zcr, dtype=np.float32)
    if phrase.beat_times is not None:
        arrays["beat_times"] = np.asarray(phrase.beat_times, dtype=np.float64)
    return arrays


def _phrase_entry(phrase: PhraseRecord) -> dict[str, Any]:
    entry: dict[str, Any] = {
        "phrase_id": phrase.phrase_id,
        "start_time": round(float(phrase.start_time), TIME_DECIMALS),
        "end_time": round(float(phrase.end_time), TIME_DECIMALS),
        "duration": round(float(phrase.duration), TIME_DECIMALS),
        "num_bars": int(phrase.num_bars),
    }
    if phrase.tempo is not None:
        entry["tempo"] = float(phrase.tempo)
    if phrase.beat_times is not None:
        entry["beat_times"] = [round(float(b), TIME_DECIMALS) for b in phrase.beat_times]
    if phrase.section is not None:
        entry["section"] = phrase.section
    return entry


def _write_phrase_files(folder: Path, phrase: PhraseRecord) -> None:
    audio_path = folder / f"{phrase.phrase_id}{AUDIO_SUFFIX}"
    if phrase.audio is not None:
        arrays = _audio_arrays(phrase.audio, phrase)
        write_atomic(audio_path, _encoded(lambda f: np.savez(f, **arrays)))  # type: ignore[arg-type]
    else:
        audio_path.unlink(missing_ok=True)
    motion_path = folder / f"{phrase.phrase_id}{MOTION_SUFFIX}"
    if phrase.motion is not None:
        motion = np.ascontiguousarray(phrase.motion, dtype=np.float32)
        write_atomic(motion_path, _encoded(lambda f: np.save(f, motion, allow_pickle=False)))
    else:
        motion_path.unlink(missing_ok=True)  # a stale motion file would contradict the phrase


def write_track(
    root: str | Path,
    track_id: str,
    phrases: Sequence[PhraseRecord],
    *,
    tempo: float | None = None,
    audio_fps: float | None = None,
    motion_fps: float | None = None,
    style: str | None = None,
    key: str | None = None,
    mode: str | None = None,
) -> Path:
    """Write one track in the on-disk format and return its folder.

    Validates ids, times, shapes and finiteness before anything is written.
    """
    check_id(track_id, "track_id")
    if not phrases:
        raise DataError("a track needs at least one phrase", key=track_id)
    seen: set[str] = set()
    for phrase in phrases:
        check_id(phrase.phrase_id, f"{track_id}/phrase_id")
        if phrase.phrase_id in seen:
            raise DataError("duplicate phrase_id", key=f"{track_id}/{phrase.phrase_id}")
        seen.add(phrase.phrase_id)
        _check_phrase(phrase)
    if tempo is not None and not (math.isfinite(tempo) and tempo > 0):
        raise DataError("tempo must be finite and positive", key=track_id, found=tempo)
    folder = Path(root) / track_id
    folder.mkdir(parents=True, exist_ok=True)
    for phrase in phrases:
        _write_phrase_files(folder, phrase)
    meta = _metadata(track_id, phrases, tempo, audio_fps, motion_fps, style, key, mode)
    text = json.dumps(meta, indent=1, allow_nan=False).encode("utf-8")
    write_atomic(folder / METADATA_NAME, text)
    return folder


def _metadata(
    track_id: str,
    phrases: Sequence[PhraseRecord],
    tempo: float | None,
    audio_fps: float | None,
    motion_fps: float | None,
    style: str | None,
    key: str | None,
    mode: str | None,
) -> dict[str, Any]:
    meta: dict[str, Any] = {"track_id": track_id}
    optional = {
        "tempo": tempo,
        "key": key,
        "mode": mode,
        "style": style,
        "audio_fps": audio_fps,
        "motion_fps": motion_fps,
    }
    for name, value in optional.items():
        if value is not None:
            meta[name] = float(value) if isinstance(value, int | float) else value
    meta["phrases"] = [_phrase_entry(p) for p in phrases]
    return meta
