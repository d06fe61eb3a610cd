"""Helpers of the real-inputs tests: the real data folders, reading tracks back, audio files."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf


@dataclass(frozen=True)
class Phrase:
    track: str
    meta: dict  # the track's metadata.json
    entry: dict  # this phrase's entry
    motion: np.ndarray  # (F, 25)
    audio: dict  # arrays of the .audio.npz

    @property
    def beats(self) -> np.ndarray:
        return np.asarray(self.entry["beat_times"])


def read_track(folder: Path) -> list[Phrase]:
    """Every phrase of a track folder, read with numpy/json only (not the loader)."""
    meta = json.loads((folder / "metadata.json").read_text(encoding="utf-8"))
    phrases = []
    for entry in meta["phrases"]:
        pid = entry["phrase_id"]
        motion_file = folder / f"{pid}.motion.npy"
        motion = np.load(motion_file, allow_pickle=False) if motion_file.exists() else None
        audio_file = folder / f"{pid}.audio.npz"
        audio = {}
        if audio_file.exists():
            with np.load(audio_file, allow_pickle=False) as npz:
                audio = {k: npz[k] for k in npz.files}
        phrases.append(Phrase(folder.name, meta, entry, motion, audio))
    return phrases


def write_wav(path: Path, y: np.ndarray, sr: int, subtype: str = "PCM_16") -> Path:
    sf.write(path, y, sr, subtype=subtype)
    return path


def tiled_loop(path: Path, sr: int, seconds: float) -> tuple[np.ndarray, float]:
    """A loop resampled to ``sr`` and tiled to ``seconds``; also its length in seconds."""
    import librosa

    data, rate = sf.read(path, dtype="float32", always_2d=True)
    y = librosa.resample(data.mean(axis=1), orig_sr=rate, target_sr=sr)
    reps = int(np.ceil(seconds * sr / y.size))
    return np.tile(y, reps)[: int(seconds * sr)], data.shape[0] / rate
