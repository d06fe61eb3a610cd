"""PhraseDataset: phrases as fixed-length channel-first tensors for training.

``dataset[key]`` with ``key`` an ``int`` position (no augmentation) or ``(position,
sample_seed)`` (augmentation RNG ``np.random.default_rng(sample_seed)`` when ``train``) returns::

    {"motion": (25, F) float32, "audio": (D, F) float32, "tempo": float (0.0 when unknown),
     "track_id": str, "phrase_id": str, "beat_times": (K,) s, "bar_times": (M,) s,
     "index": int (the position), "loader_index": int, "fps": F / duration, "duration": s}

with ``F = data.target_frames``: both streams are sampled on one clock, ``F`` frames evenly over
the phrase (SciPy linear interpolation), so audio and motion stay in sync and beat times (seconds
from the phrase start) map to frames as ``t * fps``. Values are normalised when a
:class:`Normalizer` is given.

Caching (``data.cache``): ``auto`` (default: ``memory`` when the prepared phrases fit
``data.cache_memory_mb``, else ``disk``; ``data.cache.cache_mode``); ``none``; ``memory`` (per
process: with DataLoader workers use ``persistent_workers``); ``disk`` (``data.cache_dir``,
default ``~/.cache/cc_motiongen/phrases``), so the second epoch reads no audio archives. The
constructor touches no file.

Load errors: the failing phrase is counted, logged with its id and replaced by the
next loadable one; once the failed fraction of the dataset exceeds ``data.max_error_fraction``,
the dataset raises a DataError instead of training on a biased set. Counts are per process
(each DataLoader worker and each DDP rank counts its own failures against the dataset size).

With ``history > 0`` (a context model: ``unet.history_context``) an item also carries its
phrase history (``data/history.py``): ``"history" (H, 2C)`` summaries of the previous phrases of
the same track in this dataset (never another track's, never a later phrase; most recent first;
normalised, un-augmented), ``"history_count"``, ``"position" (2,)``, ``"bar_phase"``,
``"has_bars"``, ``"style_id"`` and ``"section_id"``.

Additive motion noise (``data.motion_noise_std``) is drawn after normalisation, so its std is in
units of each channel's std; without a normaliser it is in raw units.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from cc_motiongen.config import DataConfig
from cc_motiongen.data.augment import (
    AudioLayout,
    PreparedPhrase,
    augment,
    resample_at,
    resample_motion,
)
from cc_motiongen.data.cache import DiskCache, cache_key, cache_mode, default_cache_dir
from cc_motiongen.data.history import (
    SECTIONS,
    STYLES,
    PhraseHistory,
    bar_phase,
    build_history,
    label_id,
    phrase_summary,
)
from cc_motiongen.data.loader import PhraseLoader, PhraseRef
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import PhraseData

logger = logging.getLogger(__name__)


def prepare_phrase(phrase: PhraseData, frames: int) -> PreparedPhrase:
    """Motion and stacked audio sampled at ``frames`` evenly spaced times over the phrase."""
    if phrase.motion is None:
        raise DataError(
            "phrase has no motion file; it cannot be a training sample",
            key=f"{phrase.track_id}/{phrase.phrase_id}",
        )
    times = np.arange(frames) * (phrase.duration / frames)
    return PreparedPhrase(
        motion=resample_motion(phrase.motion, phrase.motion_fps, times),
        audio=resample_at(phrase.audio.stack(), phrase.audio.fps, times),
        tempo=phrase.tempo,
        beat_times=np.asarray(phrase.beat_times, dtype=np.float64),
        bar_times=np.asarray(phrase.bar_times, dtype=np.float64),
        fps=frames / phrase.duration,
        duration=phrase.duration,
    )


class PhraseDataset(Dataset):
    """Training phrases of a :class:`PhraseLoader` (default: every phrase with motion)."""

    def __init__(
        self,
        loader: PhraseLoader,
        data: DataConfig = DataConfig(),
        normalizer: Normalizer | None = None,
        train: bool = False,
        indices: Sequence[int] | None = None,
        history: int = 0,
    ) -> None:
        self.loader, self.data, self.normalizer, self.train = loader, data, normalizer, train
        if indices is None:
            indices = [i for i in range(len(loader)) if loader.has_motion(i)]
        self.indices = [int(i) for i in indices]
        self.history = history
        self._before = track_order(loader, self.indices) if history else {}
        self.layout = AudioLayout.from_config(loader.audio)
        self._memory: dict[int, PreparedPhrase] = {}
        self._disk = None
        self.cache = cache_mode(data, len(self.indices), loader.motion.channels + self.layout.width)
        if self.cache == "disk":
            self._disk = DiskCache(data.cache_dir or default_cache_dir(), loader.limits)
        self._failed: dict[int, str] = {}
        self._cache_salt = [
            data.target_frames,
            loader.audio.model_dump(mode="json"),
            loader.motion.model_dump(mode="json"),
            data.duration_tolerance_s,
        ]

    def __len__(self) -> int:
        return len(self.indices)

    @property
    def error_count(self) -> int:
        """Distinct phrases that failed to load in this process."""
        return len(self._failed)

    @property
    def failed(self) -> dict[str, str]:
        """``{"track/phrase": error message}`` of the phrases that failed in this process."""
        return {"/".join(self.ref(p)): msg for p, msg in self._failed.items()}

    def ref(self, position: int) -> PhraseRef:
        return self.loader.ref(self.indices[position])

    # ------------------------------------------------------------------ preparation and caches

    def prepared(self, position: int) -> PreparedPhrase:
        """The un-augmented, un-normalised sample at ``position``; raises DataError."""
        if position in self._memory:
            return self._memory[position]
        index = self.indices[position]
        key = self._cache_key(index) if self._disk is not None else ""
        phrase = self._disk.get(key) if self._disk is not None else None
        if phrase is None:
            phrase = prepare_phrase(self.loader.load(index), self.data.target_frames)
            if self._disk is not None:
                self._disk.put(key, phrase)
        if self.cache == "memory":
            self._memory[position] = phrase
        return phrase

    def _cache_key(self, index: int) -> str:
        return cache_key([self.loader.fingerprint(index), *self._cache_salt])

    def sample_arrays(self, position: int) -> PreparedPhrase:
        """Like :meth:`prepared`, with the fallback on load errors (used by Normalizer)."""
        return self._prepared_with_fallback(position)[1]

    def _prepared_with_fallback(self, position: int) -> tuple[int, PreparedPhrase]:
        size = len(self)
        for step in range(size):
            candidate = (position + step) % size
            if candidate in self._failed:
                continue
            try:
                return candidate, self.prepared(candidate)
            except DataError as exc:
                self._record_failure(candidate, exc)
        raise DataError("no phrase of the dataset could be loaded", found=f"{size} failed")

    def _record_failure(self, position: int, exc: DataError) -> None:
        self._failed[position] = str(exc)
        ref = self.ref(position)
        size, limit = len(self), self.data.max_error_fraction
        fraction = len(self._failed) / size
        logger.warning(
            "phrase %s/%s failed to load (%s); %d of %d failed so far, using another",
            ref.track_id,
            ref.phrase_id,
            exc,
            len(self._failed),
            size,
        )
        if fraction > limit:
            raise DataError(
                f"{len(self._failed)} of {size} phrases failed to load ({fraction:.1%}), more "
                f"than data.max_error_fraction = {limit:.1%}; fix the corpus (see the log for "
                f"each phrase) instead of training on a biased subset; last: {ref.track_id}/"
                f"{ref.phrase_id}",
                expected=f"<= {limit:.1%} failed",
                found=f"{fraction:.1%}",
            ) from exc

    # ------------------------------------------------------------------ items

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        position, seed = _parse_key(key, len(self))
        position, phrase = self._prepared_with_fallback(position)
        rng = np.random.default_rng(seed) if self.train and seed is not None else None
        if rng is not None:
            phrase = augment(phrase, self.data, self.layout, rng)
        motion, audio = phrase.motion, phrase.audio
        if self.normalizer is not None:
            motion = self.normalizer.normalize_motion(motion)
            audio = self.normalizer.normalize_audio(audio)
        if rng is not None and self.data.motion_noise_std > 0:
            motion = motion + rng.normal(0.0, self.data.motion_noise_std, motion.shape)
        ref = self.ref(position)
        item = {
            "motion": torch.from_numpy(np.ascontiguousarray(motion.T, dtype=np.float32)),
            "audio": torch.from_numpy(np.ascontiguousarray(audio.T, dtype=np.float32)),
            "tempo": 0.0 if phrase.tempo is None else float(phrase.tempo),
            "track_id": ref.track_id,
            "phrase_id": ref.phrase_id,
            "beat_times": phrase.beat_times.copy(),  # copies: the cache keeps its own
            "bar_times": phrase.bar_times.copy(),
            "index": position,
            "loader_index": self.indices[position],
            "fps": phrase.fps,
            "duration": phrase.duration,
        }
        if self.history:
            item |= history_item(self.phrase_history(position))
        return item

    def phrase_history(self, position: int) -> PhraseHistory:
        """The history of the phrase at ``position``: the previous phrases of its track that are
        in this dataset (ground truth, normalised), its position, bar phase and labels."""
        index = self.indices[position]
        ref, meta = self.loader.ref(index), self.loader.phrase_metadata(index)
        track = self.loader.metadata(ref.track_id)
        before = self._before[position]
        summaries = [phrase_summary(self._normalized_motion(p)) for p in before[-self.history :]]
        song = max(p.end_time for p in track.phrases)
        prepared = self.prepared(position)
        return build_history(
            summaries,
            self.history,
            2 * prepared.motion.shape[1],
            index=len(before),
            start_fraction=meta.start_time / song,
            phase=bar_phase(prepared.bar_times, prepared.tempo),
            style_id=label_id(STYLES, track.style),
            section_id=label_id(SECTIONS, meta.section),
        )

    def _normalized_motion(self, position: int) -> np.ndarray:
        motion = self.prepared(position).motion
        return motion if self.normalizer is None else self.normalizer.normalize_motion(motion)

    def with_normalizer(self, normalizer: Normalizer | None) -> PhraseDataset:
        """A copy that normalises with ``normalizer`` (caches and failure counts are shared)."""
        twin = PhraseDataset(
            self.loader, self.data, normalizer, self.train, self.indices, self.history
        )
        twin._memory, twin._disk, twin._failed = self._memory, self._disk, self._failed
        return twin


def track_order(loader: PhraseLoader, indices: Sequence[int]) -> dict[int, list[int]]:
    """For each position of ``indices``: the positions of the earlier phrases (by start time)
    of the same track among ``indices``, oldest first."""
    tracks: dict[str, list[tuple[float, int]]] = {}
    for position, index in enumerate(indices):
        start = loader.phrase_metadata(index).start_time
        tracks.setdefault(loader.ref(index).track_id, []).append((start, position))
    before: dict[int, list[int]] = {}
    for phrases in tracks.values():
        ordered = [p for _, p in sorted(phrases)]
        for k, position in enumerate(ordered):
            before[position] = ordered[:k]
    return before


def history_item(history: PhraseHistory) -> dict[str, Any]:
    """The item fields of a phrase history (tensors and plain values, see the docstring)."""
    return {
        "history": torch.from_numpy(history.summaries.copy()),
        "history_count": history.count,
        "position": torch.from_numpy(history.position.copy()),
        "bar_phase": history.bar_phase,
        "has_bars": history.has_bars,
        "style_id": history.style_id,
        "section_id": history.section_id,
    }


HISTORY_KEYS = ("history_count", "bar_phase", "has_bars", "style_id", "section_id")
HISTORY_DTYPES = (torch.long, torch.float32, torch.bool, torch.long, torch.long)


def _parse_key(key: Any, size: int) -> tuple[int, int | None]:
    if isinstance(key, tuple) and len(key) == 2:
        position, seed = key
    elif isinstance(key, int | np.integer) and not isinstance(key, bool):
        position, seed = key, None
    else:
        raise TypeError(f"dataset keys are int or (int, sample_seed), found {key!r}")
    position = int(position)
    if not -size <= position < size:
        raise IndexError(f"position {position} out of range for {size} phrases")
    return position % size, None if seed is None else int(seed)


def collate_phrases(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack items into ``motion (B, 25, F)``, ``audio (B, D, F)`` and ``(B,)`` tensors.

    Ids and beat/bar times (which differ in length) stay lists.
    """
    if not items:
        raise ShapeError("cannot collate an empty batch", expected=">= 1 item", found=0)
    for name in ("motion", "audio"):
        shapes = {tuple(item[name].shape) for item in items}
        if len(shapes) > 1:
            raise ShapeError(
                f"items have different {name} shapes",
                key=name,
                expected="one shape",
                found=sorted(shapes),
            )
    batch = {
        "motion": torch.stack([item["motion"] for item in items]),
        "audio": torch.stack([item["audio"] for item in items]),
        "tempo": torch.tensor([item["tempo"] for item in items], dtype=torch.float32),
        "fps": torch.tensor([item["fps"] for item in items], dtype=torch.float32),
        "duration": torch.tensor([item["duration"] for item in items], dtype=torch.float32),
        "index": torch.tensor([item["index"] for item in items], dtype=torch.long),
        "loader_index": torch.tensor([item["loader_index"] for item in items], dtype=torch.long),
        "track_id": [item["track_id"] for item in items],
        "phrase_id": [item["phrase_id"] for item in items],
        "beat_times": [item["beat_times"] for item in items],
        "bar_times": [item["bar_times"] for item in items],
    }
    if "history" in items[0]:  # a context model's items: the phrase history
        batch["history"] = torch.stack([item["history"] for item in items])  # (B, H, 2C)
        batch["position"] = torch.stack([item["position"] for item in items])  # (B, 2)
        for key, dtype in zip(HISTORY_KEYS, HISTORY_DTYPES, strict=True):
            batch[key] = torch.tensor([item[key] for item in items], dtype=dtype)  # (B,)
    return batch
