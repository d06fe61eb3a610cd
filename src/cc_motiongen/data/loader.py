"""Strict phrase loader over fsspec: local folders and ``gs://bucket/prefix`` (docs/data.md).

``PhraseLoader(root)`` lists ``<root>/<track_id>/metadata.json`` once, validates every metadata
document (:mod:`cc_motiongen.data.schema`) and indexes ``(track_id, phrase_id)``. ``load(i)``
reads ``<phrase_id>.audio.npz`` and ``<phrase_id>.motion.npy`` through the hostile-file-safe
readers of :mod:`cc_motiongen.data.safe_arrays` and checks keys, shapes, finiteness and that
audio, motion and metadata durations agree. A phrase without a motion file loads as an inference
condition (``motion=None``).

Timing: the audio frame rate is the metadata ``audio_fps`` or ``sample_rate /
hop_length``; beat times (seconds from the phrase start) come from the archive, else from the
metadata, else an even grid from the tempo; bars are every ``audio.beats_per_bar``-th beat.

Storage goes through :mod:`cc_motiongen.storage` (fsspec; gcsfs for ``gs://``, the ``[gcs]``
extra): with ``STORAGE_EMULATOR_HOST`` set, the loader talks to that endpoint with anonymous
credentials (tests use gcp-storage-emulator on 127.0.0.1); otherwise gcsfs finds credentials in
the usual way. A storage failure is a :class:`~cc_motiongen.errors.DataError` naming the file.
"""

from __future__ import annotations

import logging
import os
import posixpath
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cc_motiongen.config import AudioConfig, DataConfig, MotionConfig
from cc_motiongen.data.safe_arrays import ArrayLimits, check_array, read_npy, read_npz
from cc_motiongen.data.schema import (
    METADATA_NAME,
    PhraseMetadata,
    TrackMetadata,
    even_beat_grid,
    is_valid_id,
    parse_metadata,
    phrase_tempo,
)
from cc_motiongen.errors import DataError
from cc_motiongen.storage import failures, file_version, filesystem, is_local
from cc_motiongen.types import AUDIO_FIELDS, AudioFeatures, PhraseData

logger = logging.getLogger(__name__)

AUDIO_SUFFIX = ".audio.npz"
MOTION_SUFFIX = ".motion.npy"
AUDIO_KEYS = (*AUDIO_FIELDS, "zcr", "beat_times")
SCALAR_KEYS = ("rms", "spectral_centroid", "onset_strength", "zcr")
MIN_FRAMES = 2  # a derivative (and linear resampling) needs two frames


class PhraseRef(NamedTuple):
    track_id: str
    phrase_id: str


@dataclass(frozen=True)
class _Entry:
    ref: PhraseRef
    track: TrackMetadata
    phrase: PhraseMetadata
    has_motion: bool
    fingerprint: str


class PhraseLoader:
    """Index and strict loading of every phrase under ``root`` (local path or ``gs://``)."""

    def __init__(
        self,
        root: str | Path,
        audio: AudioConfig = AudioConfig(),
        data: DataConfig = DataConfig(),
        motion: MotionConfig = MotionConfig(),
    ) -> None:
        self.root = str(root)
        self.audio, self.data, self.motion = audio, data, motion
        self.limits = ArrayLimits(data.max_array_elements, data.max_npz_bytes)
        with failures("open the data root", self.root, DataError):
            self._fs, self._path = filesystem(self.root)
        self._files = self._list_files()
        self._tracks = self._read_tracks()
        self._entries = self._build_index()

    # ------------------------------------------------------------------ index

    def _list_files(self) -> dict[str, dict[str, Any]]:
        """``{"track/name": info}`` for files exactly two levels below the root."""
        with failures("list the data root", self.root, DataError):
            if not self._fs.isdir(self._path):
                raise DataError("data root is not a folder", file=self.root)
            found = self._fs.find(self._path, maxdepth=2, detail=True)
        prefix = self._path + "/"
        files = {}
        for path, info in found.items():
            rel = path[len(prefix) :] if path.startswith(prefix) else None
            if rel is not None and rel.count("/") == 1:
                files[rel] = info
        return files

    def _read_tracks(self) -> dict[str, TrackMetadata]:
        names = sorted(
            rel.split("/")[0] for rel in self._files if rel.endswith("/" + METADATA_NAME)
        )
        tracks = {}
        for name in names:
            if not is_valid_id(name):
                raise DataError(
                    "track folder name is not a valid id",
                    file=posixpath.join(self._path, name, METADATA_NAME),
                    expected="^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$",
                    found=repr(name),
                )
            file = self._join(name, METADATA_NAME)
            raw = self._read(file, self.data.max_metadata_bytes, f"{name}/{METADATA_NAME}")
            meta = parse_metadata(raw, file)
            if meta.track_id != name:
                raise DataError(
                    "track_id differs from its folder name",
                    file=file,
                    key="$.track_id",
                    expected=name,
                    found=meta.track_id,
                )
            tracks[name] = meta
        return tracks

    def _build_index(self) -> list[_Entry]:
        entries = []
        for name, meta in self._tracks.items():
            for phrase in meta.phrases:
                audio_rel = f"{name}/{phrase.phrase_id}{AUDIO_SUFFIX}"
                motion_rel = f"{name}/{phrase.phrase_id}{MOTION_SUFFIX}"
                stamp = "|".join(
                    file_version(self._files.get(rel))
                    for rel in (f"{name}/{METADATA_NAME}", audio_rel, motion_rel)
                )
                entries.append(
                    _Entry(
                        PhraseRef(name, phrase.phrase_id),
                        meta,
                        phrase,
                        motion_rel in self._files,
                        stamp,
                    )
                )
        return entries

    # ------------------------------------------------------------------ public index API

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def refs(self) -> list[PhraseRef]:
        """``PhraseRef(track_id, phrase_id)`` of every phrase, in index order (a new list)."""
        return [entry.ref for entry in self._entries]

    def ref(self, index: int) -> PhraseRef:
        return self._entry(index).ref

    @property
    def track_ids(self) -> list[str]:
        """Sorted ids of every track with a metadata.json."""
        return list(self._tracks)

    def metadata(self, track_id: str) -> TrackMetadata:
        return self._tracks[track_id]

    def phrase_metadata(self, index: int) -> PhraseMetadata:
        return self._entry(index).phrase

    def has_motion(self, index: int) -> bool:
        """Whether the phrase has a motion file (False: an inference-only phrase)."""
        return self._entry(index).has_motion

    def fingerprint(self, index: int) -> str:
        """Sizes and versions of the phrase's files at indexing time (for caches)."""
        entry = self._entry(index)
        return f"{self.root}|{entry.ref.track_id}|{entry.ref.phrase_id}|{entry.fingerprint}"

    def _entry(self, index: int) -> _Entry:
        if not -len(self._entries) <= index < len(self._entries):
            raise IndexError(f"phrase index {index} out of range 0..{len(self._entries) - 1}")
        return self._entries[index]

    # ------------------------------------------------------------------ reading

    def _join(self, track_id: str, name: str) -> str:
        """Path of a file in a track folder, refused unless it stays under the root."""
        path = posixpath.join(self._path, track_id, name)
        if is_local(self._fs):
            resolved = os.path.realpath(path)
            inside = resolved.startswith(self._path.rstrip(os.sep) + os.sep)
        else:
            resolved = posixpath.normpath(path)
            inside = resolved.startswith(self._path + "/")
        if not inside or not is_valid_id(track_id):
            raise DataError(
                "path leaves the data root (a symbolic link or an invalid id)",
                file=path,
                expected=f"under {self.root}",
                found=resolved,
            )
        return resolved

    def _read(self, path: str, limit: int, rel: str) -> bytes:
        info = self._files.get(rel)
        size = None if info is None else info.get("size")
        if size is not None and size > limit:
            raise DataError(
                "file is larger than the configured limit",
                file=path,
                expected=f"<= {limit} bytes",
                found=size,
            )
        with failures("read the file", path, DataError):
            try:
                raw = self._fs.cat_file(path)
            except FileNotFoundError as exc:
                raise DataError("file is missing", file=path) from exc
        if len(raw) > limit:
            raise DataError(
                "file is larger than the configured limit",
                file=path,
                expected=f"<= {limit} bytes",
                found=len(raw),
            )
        return bytes(raw)

    def load(self, index: int) -> PhraseData:
        """Load and check phrase ``index``; every problem is a DataError naming the file."""
        entry = self._entry(index)
        track, phrase = entry.track, entry.phrase
        name = f"{phrase.phrase_id}{AUDIO_SUFFIX}"
        audio_file = self._join(track.track_id, name)
        raw = self._read(audio_file, self.data.max_npz_bytes, f"{track.track_id}/{name}")
        arrays = read_npz(raw, audio_file, self.limits, AUDIO_KEYS)
        audio_fps = track.audio_fps or self.audio.fps
        features = self._features(arrays, audio_file, audio_fps)
        motion_fps = track.motion_fps or self.motion.fps
        motion = self._load_motion(entry) if entry.has_motion else None
        self._check_durations(features, motion, motion_fps, phrase.duration, audio_file)
        beats = self._beat_times(arrays.get("beat_times"), phrase, audio_file)
        tempo = phrase_tempo(phrase.tempo or track.tempo, beats)
        if beats is None:
            beats = even_beat_grid(tempo, phrase.duration)
        return PhraseData(
            track_id=track.track_id,
            phrase_id=phrase.phrase_id,
            audio=features,
            motion=motion,
            tempo=tempo,
            beat_times=beats,
            bar_times=beats[:: self.audio.beats_per_bar].copy(),
            duration=phrase.duration,
            motion_fps=motion_fps,
            key=track.key,
            mode=track.mode,
            style=track.style,
            section=phrase.section,
        )

    def _features(self, arrays: dict[str, np.ndarray], file: str, fps: float) -> AudioFeatures:
        required = list(AUDIO_FIELDS) + (["zcr"] if self.audio.include_zcr else [])
        missing = [key for key in required if key not in arrays]
        if missing:
            raise DataError(
                "audio archive lacks required keys",
                file=file,
                key=missing[0],
                expected=", ".join(required),
                found=", ".join(sorted(arrays)),
            )
        widths = {
            "mel": self.audio.n_mels,
            "chroma": self.audio.n_chroma,
            "mfcc": self.audio.n_mfcc,
        }
        frames = arrays["rms"].shape[0] if arrays["rms"].ndim == 1 else -1
        for key in required:
            want = (frames, widths[key]) if key in widths else (frames,)
            check_array(arrays[key], want, file, key)
        if frames < MIN_FRAMES:
            raise DataError(
                "audio has too few frames",
                file=file,
                key="rms",
                expected=f">= {MIN_FRAMES}",
                found=frames,
            )
        return AudioFeatures(
            **{key: arrays[key] for key in AUDIO_FIELDS},
            fps=fps,
            zcr=arrays["zcr"] if self.audio.include_zcr else None,
        )

    def _load_motion(self, entry: _Entry) -> np.ndarray:
        name = f"{entry.ref.phrase_id}{MOTION_SUFFIX}"
        file = self._join(entry.ref.track_id, name)
        raw = self._read(file, self.data.max_npz_bytes, f"{entry.ref.track_id}/{name}")
        motion = read_npy(raw, file, self.limits, key="motion")
        frames = motion.shape[0] if motion.ndim == 2 else -1
        check_array(motion, (frames, self.motion.channels), file, "motion")
        if frames < MIN_FRAMES:
            raise DataError(
                "motion has too few frames",
                file=file,
                key="motion",
                expected=f">= {MIN_FRAMES}",
                found=frames,
            )
        return motion.astype(np.float32, copy=False)

    def _check_durations(
        self,
        audio: AudioFeatures,
        motion: np.ndarray | None,
        motion_fps: float,
        duration: float,
        file: str,
    ) -> None:
        tol = self.data.duration_tolerance_s
        audio_s = audio.frames / audio.fps
        if abs(audio_s - duration) > tol:
            raise DataError(
                "audio length disagrees with the phrase duration in metadata",
                file=file,
                expected=f"{duration:.3f} s +- {tol}",
                found=f"{audio.frames} frames / {audio.fps:.3f} fps = {audio_s:.3f} s",
            )
        if motion is not None and abs(motion.shape[0] / motion_fps - audio_s) > tol:
            motion_s = motion.shape[0] / motion_fps
            raise DataError(
                "audio and motion durations disagree (data.duration_tolerance_s)",
                file=file,
                expected=f"{audio_s:.3f} s +- {tol}",
                found=f"{motion.shape[0]} frames / {motion_fps} fps = {motion_s:.3f} s",
            )

    def _beat_times(
        self, stored: np.ndarray | None, phrase: PhraseMetadata, file: str
    ) -> np.ndarray | None:
        if stored is None:
            return None if phrase.beat_times is None else np.asarray(phrase.beat_times, float)
        beats = stored.astype(np.float64)
        check_array(beats, (beats.shape[0] if beats.ndim == 1 else -1,), file, "beat_times")
        tol = self.data.duration_tolerance_s
        if beats.size and (beats[0] < -tol or beats[-1] > phrase.duration + tol):
            raise DataError(
                "beat_times must be seconds from the phrase start",
                file=file,
                key="beat_times",
                expected=f"within [0, {phrase.duration}]",
                found=f"[{beats[0]:.3f}, {beats[-1]:.3f}]",
            )
        if beats.size > 1 and np.any(np.diff(beats) <= 0):
            raise DataError("beat_times must be strictly increasing", file=file, key="beat_times")
        return beats
