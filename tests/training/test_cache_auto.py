"""``data.cache: auto`` and the prefetching loader: the default path keeps prepared
phrases in memory when they fit ``data.cache_memory_mb`` (else on disk) and makes the next
batches in a thread, and neither changes a batch: the first batches are bit-identical whatever
the cache mode and the prefetch depth."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
import torch
from torch.utils.data import Dataset

from cc_motiongen.config import DataConfig, load_settings
from cc_motiongen.data.cache import cache_mode, prepared_bytes
from cc_motiongen.errors import DataError
from cc_motiongen.training.data_order import ResumableOrder
from cc_motiongen.training.train_data import (
    PrefetchingLoader,
    batch_loader,
    prefetched,
    prepare_train_data,
)

BATCHES = 5
BATCH = 3
DRAWN = ("motion", "audio", "t", "noise", "drop", "index")
SETTINGS = {"target_frames": 16, "time_stretch": 0.2, "energy_scale": 0.2, "motion_noise_std": 0.1}


def _batches(corpus: Path, tmp_path: Path, prefetch: int = 0, **data: object) -> list[dict]:
    settings = load_settings(data={**SETTINGS, "cache_dir": str(tmp_path / "cache"), **data})
    train = prepare_train_data(str(corpus), settings).train
    order = ResumableOrder(len(train), seed=3, stop=BATCHES * BATCH)  # runs over 1+ epochs
    loader = batch_loader(train, order, BATCH, seed=3, workers=0, pin=False, prefetch=prefetch)
    return [{k: batch[k] for k in DRAWN} for batch in loader]


def test_auto_is_memory_when_the_phrases_fit_the_budget_else_disk() -> None:
    one = prepared_bytes(1, 256, 188)
    assert one == 256 * 188 * 4 + 4096
    assert cache_mode(DataConfig(), 1000, 188) == "memory"  # ~190 MB of the default 512 MB
    assert cache_mode(DataConfig(), 4000, 188) == "disk"
    assert cache_mode(DataConfig(cache_memory_mb=one / 2**20), 2, 188) == "disk"
    assert cache_mode(DataConfig(cache="none"), 1, 188) == "none"  # a chosen mode is kept
    assert DataConfig().cache == "auto"


def test_the_first_batches_do_not_depend_on_the_cache_or_the_prefetch(
    corpus: Path, tmp_path: Path
) -> None:
    reference = _batches(corpus, tmp_path / "none", cache="none")
    assert len(reference) == BATCHES
    runs = {
        "memory": _batches(corpus, tmp_path / "memory", cache="memory"),
        "disk, written": _batches(corpus, tmp_path / "disk", cache="disk"),
        "disk, read back": _batches(corpus, tmp_path / "disk", cache="disk"),
        "auto": _batches(corpus, tmp_path / "auto"),
        "auto, over budget": _batches(corpus, tmp_path / "small", cache_memory_mb=1e-3),
        "auto, prefetch 2": _batches(corpus, tmp_path / "auto", prefetch=2),
        "none, prefetch 2": _batches(corpus, tmp_path / "none", prefetch=2, cache="none"),
        "disk, prefetch 1": _batches(corpus, tmp_path / "disk", prefetch=1, cache="disk"),
    }
    for name, batches in runs.items():
        assert len(batches) == BATCHES, name
        for k, (ours, ref) in enumerate(zip(batches, reference, strict=True)):
            for key in DRAWN:
                assert torch.equal(ours[key], ref[key]), (name, k, key)
    assert len(list((tmp_path / "small" / "cache").glob("*.npz"))) > 0  # auto chose disk
    assert not (tmp_path / "auto" / "cache").exists()  # auto chose memory


def test_auto_resolves_once_for_the_corpus_and_prefetches_only_decoding(
    corpus: Path, tmp_path: Path
) -> None:
    data = prepare_train_data(str(corpus), load_settings(data=SETTINGS))
    assert data.train.base.cache == "memory"  # type: ignore[attr-defined]
    assert data.val is None or data.val.base.cache == "memory"  # type: ignore[attr-defined]
    keys = list(ResumableOrder(len(data.train), seed=0, stop=6))
    memory = batch_loader(data.train, keys, BATCH, seed=0, workers=0, pin=False, prefetch=2)
    assert isinstance(memory, PrefetchingLoader) and memory.depth == 0  # nothing to decode
    disk = load_settings(data={**SETTINGS, "cache": "disk", "cache_dir": str(tmp_path)})
    train = prepare_train_data(str(corpus), disk).train
    loader = batch_loader(train, keys, BATCH, seed=0, workers=0, pin=False, prefetch=2)
    assert loader.depth == 2  # type: ignore[attr-defined]
    with_workers = batch_loader(train, keys, BATCH, seed=0, workers=1, pin=False, prefetch=2)
    assert with_workers.depth == 0  # type: ignore[attr-defined]


class _Failing(Dataset):
    """Items 0, 1, ...; item ``bad`` raises a DataError (as a corpus past its error budget)."""

    def __init__(self, bad: int) -> None:
        self.bad = bad

    def __len__(self) -> int:
        return 10

    def __getitem__(self, i: int) -> int:
        if i == self.bad:
            raise DataError("phrase failed", key=str(i))
        return i


def _prefetch_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "ccmg-prefetch" and t.is_alive()]


def test_prefetch_keeps_the_order_raises_errors_and_stops_its_thread() -> None:
    assert list(prefetched(iter(range(50)), 3)) == list(range(50))
    items = prefetched(iter(_Failing(4)[i] for i in range(10)), 2)
    assert [next(items) for _ in range(4)] == [0, 1, 2, 3]
    with pytest.raises(DataError, match="phrase failed"):
        next(items)
    dropped = prefetched(iter(range(1000)), 2)
    assert next(dropped) == 0
    dropped.close()  # the consumer stops early (a preempted run): the thread ends too
    assert not _prefetch_threads()
