"""On-disk cache of prepared phrases.

One uncompressed ``.npz`` per phrase, named by a hash of the phrase's file fingerprints (sizes and
versions at indexing time) and of every setting that shapes the prepared arrays, so a rewritten
corpus or a new ``target_frames`` never reads a stale entry. Entries are written to a temporary
name and renamed (safe with several DataLoader workers), and read back through the same
hostile-file-safe reader as the corpus. Nothing is created until the first ``put``.

``data.cache: auto`` (the default) is resolved by :func:`cache_mode` before anything is loaded:
``memory`` when the prepared phrases, estimated from their count and shape
(:func:`prepared_bytes`: float32 ``(target_frames, motion + audio channels)`` each), fit
``data.cache_memory_mb``, else ``disk``. The mode changes where a prepared phrase is kept, never
its values (the disk entry holds the same float32 arrays), so batches do not depend on it.
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cc_motiongen.atomic import write_atomic
from cc_motiongen.config import DataConfig
from cc_motiongen.data.augment import PreparedPhrase
from cc_motiongen.data.safe_arrays import ArrayLimits, read_npz
from cc_motiongen.errors import DataError

logger = logging.getLogger(__name__)

CACHE_VERSION = 3
CACHE_KEYS = ("frames", "timing")
HEAD = 6  # tempo (NaN: unknown), fps, duration, beat count, bar count, motion channels
CACHE_DIR_ENV = "XDG_CACHE_HOME"
PHRASE_OVERHEAD_BYTES = 4096  # beat and bar times, array and object headers, per phrase
CacheMode = Literal["none", "memory", "disk"]


def prepared_bytes(phrases: int, frames: int, channels: int) -> int:
    """Estimated memory of ``phrases`` prepared phrases of ``frames`` x ``channels`` float32."""
    return phrases * (frames * channels * 4 + PHRASE_OVERHEAD_BYTES)


def cache_mode(data: DataConfig, phrases: int, channels: int) -> CacheMode:
    """``data.cache`` with ``auto`` resolved for ``phrases`` of ``channels`` (motion + audio)."""
    if data.cache != "auto":
        return data.cache
    need = prepared_bytes(phrases, data.target_frames, channels)
    return "memory" if need <= data.cache_memory_mb * 2**20 else "disk"


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/cc_motiongen/phrases`` (``~/.cache/...`` when unset)."""
    base = os.environ.get(CACHE_DIR_ENV) or str(Path.home() / ".cache")
    return Path(base) / "cc_motiongen" / "phrases"


def cache_key(parts: list[Any]) -> str:
    text = json.dumps([CACHE_VERSION, *parts], sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:40]


class DiskCache:
    """``get(key) -> PreparedPhrase | None`` and ``put(key, prepared)`` over one folder."""

    def __init__(self, directory: str | Path, limits: ArrayLimits) -> None:
        self.directory = Path(directory)
        self.limits = limits

    def path(self, key: str) -> Path:
        return self.directory / f"{key}.npz"

    def get(self, key: str) -> PreparedPhrase | None:
        path = self.path(key)
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            logger.warning("cannot read cache entry %s (%s); recomputing", path, exc)
            return None
        try:
            return _decode(read_npz(raw, path, self.limits, CACHE_KEYS), path)
        except DataError as exc:
            logger.warning("corrupt cache entry %s (%s); recomputing", path, exc)
            return None

    def put(self, key: str, phrase: PreparedPhrase) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        frames, timing = _encode(phrase)
        buffer = io.BytesIO()
        np.savez(buffer, frames=frames, timing=timing)
        write_atomic(self.path(key), buffer.getvalue())


def _encode(phrase: PreparedPhrase) -> tuple[np.ndarray, np.ndarray]:
    """Two members (fewer headers to parse on the hot path): frames and timing."""
    tempo = math.nan if phrase.tempo is None else phrase.tempo
    head = [
        tempo,
        phrase.fps,
        phrase.duration,
        phrase.beat_times.size,
        phrase.bar_times.size,
        phrase.motion.shape[1],
    ]
    timing = np.concatenate([np.array(head, np.float64), phrase.beat_times, phrase.bar_times])
    frames = np.concatenate([phrase.motion, phrase.audio], axis=1).astype(np.float32)
    return frames, timing


def _decode(arrays: dict[str, np.ndarray], path: Path) -> PreparedPhrase:
    missing = [k for k in CACHE_KEYS if k not in arrays]
    if missing:
        raise DataError("cache entry lacks keys", file=path, key=missing[0])
    frames, timing = arrays["frames"], arrays["timing"]
    if (
        frames.ndim != 2
        or timing.ndim != 1
        or timing.size < HEAD
        or not np.isfinite(timing[1:]).all()
    ):
        raise DataError("cache entry is malformed", file=path, found=(frames.shape, timing.shape))
    tempo, fps, duration, n_beats, n_bars, channels = timing[:HEAD]
    split = int(channels)
    if timing.size != HEAD + n_beats + n_bars or not 0 < split < frames.shape[1]:
        raise DataError("cache entry timing is malformed", file=path, key="timing")
    beats_end = HEAD + int(n_beats)
    return PreparedPhrase(
        motion=np.ascontiguousarray(frames[:, :split]),
        audio=np.ascontiguousarray(frames[:, split:]),
        tempo=None if math.isnan(tempo) else float(tempo),
        beat_times=timing[HEAD:beats_end].copy(),
        bar_times=timing[beats_end:].copy(),
        fps=float(fps),
        duration=float(duration),
    )
