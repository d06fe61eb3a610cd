"""Writes small corpora in the on-disk format (docs/data.md) with plain NumPy and json.

Independent of data/writer.py on purpose: the loader is tested against files written by hand,
including the broken ones a writer would refuse to produce.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

AUDIO_FPS = 22050 / 512
MOTION_FPS = 30.0
AUDIO_WIDTHS = {"mel": 128, "chroma": 12, "mfcc": 20}
SCALARS = ("rms", "spectral_centroid", "onset_strength")


def audio_arrays(frames: int, rng: np.random.Generator, dtype: Any = np.float32) -> dict:
    arrays = {k: rng.standard_normal((frames, w)).astype(dtype) for k, w in AUDIO_WIDTHS.items()}
    arrays.update({k: rng.random(frames).astype(dtype) for k in SCALARS})
    return arrays


def motion_array(frames: int, rng: np.random.Generator) -> np.ndarray:
    return rng.standard_normal((frames, 25)).astype(np.float32)


def phrase_entry(phrase_id: str, start: float, duration: float, **extra: Any) -> dict:
    entry = {
        "phrase_id": phrase_id,
        "start_time": start,
        "end_time": start + duration,
        "duration": duration,
        "num_bars": max(1, math.floor(duration / 2.0)),
    }
    entry.update(extra)
    return entry


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def write_track(
    root: Path,
    track_id: str,
    phrases: int = 3,
    seconds: float = 2.0,
    *,
    seed: int = 0,
    motion: bool = True,
    meta: dict[str, Any] | None = None,
) -> Path:
    """One track folder with ``phrases`` phrases of ``seconds`` each; returns the folder."""
    rng = np.random.default_rng(seed)
    folder = root / track_id
    folder.mkdir(parents=True, exist_ok=True)
    entries = []
    for k in range(phrases):
        phrase_id = f"p{k:03d}"
        save_npz(folder / f"{phrase_id}.audio.npz", audio_arrays(round(seconds * AUDIO_FPS), rng))
        if motion:
            np.save(
                folder / f"{phrase_id}.motion.npy", motion_array(round(seconds * MOTION_FPS), rng)
            )
        entries.append(phrase_entry(phrase_id, k * seconds, seconds))
    doc = {"track_id": track_id, "tempo": 120.0, "phrases": entries}
    doc.update(meta or {})
    write_metadata(folder, doc)
    return folder


def write_metadata(folder: Path, doc: Any) -> Path:
    path = folder / "metadata.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def write_raw_corpus(root: Path, tracks: int = 4, phrases: int = 3, seconds: float = 2.0) -> Path:
    """``tracks`` hand-written tracks (random arrays, no writer): what the loader must read.
    A corpus for training or sampling, keeping the latent contract, is ``tests/corpus.py``'s."""
    for t in range(tracks):
        write_track(root, f"track{t:02d}", phrases, seconds, seed=t)
    return root
