"""Data-layer throughput: batches/s of PhraseDataset from cold files, memory cache, disk cache.

Writes its own corpus of random arrays in the on-disk format (docs/data.md) to a temporary
folder, then times full passes of batch 32 at 256 frames in one process (no DataLoader workers,
so the numbers are per worker). Prints one JSON line with the three rates and their ratios.

    .venv/bin/python benchmarks/bench_data.py [--phrases 256] [--seconds 6] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from cc_motiongen.config import DataConfig
from cc_motiongen.data.dataset import PhraseDataset, collate_phrases
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.device import capabilities

AUDIO_FPS = 22050 / 512
MOTION_FPS = 30.0
BATCH = 32
FRAMES = 256


def write_corpus(root: Path, phrases: int, seconds: float, per_track: int = 8) -> None:
    rng = np.random.default_rng(0)
    audio_frames, motion_frames = round(seconds * AUDIO_FPS), round(seconds * MOTION_FPS)
    for t in range(0, phrases, per_track):
        folder = root / f"track{t // per_track:04d}"
        folder.mkdir(parents=True)
        entries = []
        for k in range(min(per_track, phrases - t)):
            pid = f"p{k:03d}"
            arrays = {
                "mel": rng.standard_normal((audio_frames, 128), np.float32),
                "chroma": rng.random((audio_frames, 12), np.float32),
                "mfcc": rng.standard_normal((audio_frames, 20), np.float32),
                "rms": rng.random(audio_frames, np.float32),
                "spectral_centroid": rng.random(audio_frames, np.float32),
                "onset_strength": rng.random(audio_frames, np.float32),
                "beat_times": np.arange(0.0, seconds, 0.5),
            }
            np.savez(folder / f"{pid}.audio.npz", **arrays)
            motion = rng.standard_normal((motion_frames, 25), np.float32)
            np.save(folder / f"{pid}.motion.npy", motion)
            start = k * seconds
            entries.append(
                {
                    "phrase_id": pid,
                    "start_time": start,
                    "end_time": start + seconds,
                    "duration": seconds,
                    "num_bars": int(seconds // 2),
                }
            )
        doc = {"track_id": folder.name, "tempo": 120.0, "phrases": entries}
        (folder / "metadata.json").write_text(json.dumps(doc))


def batches_per_second(dataset: PhraseDataset, repeats: int) -> float:
    """Best of ``repeats`` full passes (batches of 32 positions, collated)."""
    best = 0.0
    n = len(dataset) // BATCH * BATCH
    for _ in range(repeats):
        start = time.perf_counter()
        for first in range(0, n, BATCH):
            collate_phrases([dataset[i] for i in range(first, first + BATCH)])
        best = max(best, (n // BATCH) / (time.perf_counter() - start))
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phrases", type=int, default=256)
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    with tempfile.TemporaryDirectory() as tmp:
        root, cache = Path(tmp) / "corpus", Path(tmp) / "cache"
        write_corpus(root, args.phrases, args.seconds)

        def make(mode: str) -> PhraseDataset:
            data = DataConfig(target_frames=FRAMES, cache=mode, cache_dir=str(cache))
            return PhraseDataset(PhraseLoader(root, data=data), data)

        cold = batches_per_second(make("none"), args.repeats)
        memory_ds = make("memory")
        batches_per_second(memory_ds, 1)  # fill
        memory = batches_per_second(memory_ds, args.repeats)
        batches_per_second(make("disk"), 1)  # fill the disk cache
        disk_ds = make("disk")  # a fresh dataset: nothing in memory, every read from the cache
        disk = batches_per_second(disk_ds, args.repeats)
    print(
        json.dumps(
            {
                "bench": "data",
                "batch": BATCH,
                "frames": FRAMES,
                "phrases": args.phrases,
                "phrase_seconds": args.seconds,
                "cold_batches_per_s": round(cold, 2),
                "memory_batches_per_s": round(memory, 2),
                "disk_batches_per_s": round(disk, 2),
                "memory_vs_cold": round(memory / cold, 2),
                "disk_vs_cold": round(disk / cold, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
