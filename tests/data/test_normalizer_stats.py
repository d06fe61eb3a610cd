"""Normaliser: streaming statistics equal the two-pass ones; JSON round trip; both layouts."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import torch
from phrase_files import write_raw_corpus
from torch.utils.data import DataLoader

from cc_motiongen.config import DataConfig
from cc_motiongen.data.dataset import PhraseDataset, collate_phrases
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.normalize import Normalizer, RunningMoments
from cc_motiongen.errors import DataError, ShapeError

FRAMES = 32


def small_dataset(root: Path, **fields: object) -> PhraseDataset:
    data = DataConfig(target_frames=FRAMES, **fields)
    return PhraseDataset(PhraseLoader(root, data=data), data)


def test_running_moments_equal_numpy_on_uneven_chunks() -> None:
    rng = np.random.default_rng(0)
    chunks = [rng.normal(5.0, 3.0, (n, 4)) for n in (1, 7, 300, 2, 50)]
    moments = RunningMoments()
    for chunk in chunks:
        moments.update(chunk)
    mean, std = moments.result(min_std=1e-6)
    full = np.concatenate(chunks)
    np.testing.assert_allclose(mean, full.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(std, full.std(axis=0), rtol=1e-5)


def test_compute_over_a_dataset_matches_the_concatenated_arrays(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=3, phrases=2)
    ds = small_dataset(tmp_path)
    norm = Normalizer.compute(ds)
    motion = np.concatenate([ds.prepared(i).motion for i in range(len(ds))]).astype(np.float64)
    audio = np.concatenate([ds.prepared(i).audio for i in range(len(ds))]).astype(np.float64)
    np.testing.assert_allclose(norm.motion_mean, motion.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(norm.motion_std, motion.std(0), rtol=1e-5)
    np.testing.assert_allclose(norm.audio_std, audio.std(0), rtol=1e-5)
    assert norm.motion_mean.dtype == np.float32 and norm.audio_mean.shape == (163,)


def test_compute_over_training_indices_only(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=2, phrases=2)
    ds = small_dataset(tmp_path)
    part = Normalizer.compute(ds, indices=[0, 1])
    expected = np.concatenate([ds.prepared(i).motion for i in (0, 1)]).mean(0)
    np.testing.assert_allclose(part.motion_mean, expected, rtol=1e-5, atol=1e-6)


def test_compute_over_loader_and_over_batches(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=2, phrases=2)
    ds = small_dataset(tmp_path)
    batches = DataLoader(ds, batch_size=3, collate_fn=collate_phrases)
    from_batches, from_dataset = Normalizer.compute(batches), Normalizer.compute(ds)
    np.testing.assert_allclose(
        from_batches.audio_mean, from_dataset.audio_mean, rtol=1e-5, atol=1e-6
    )
    from_loader = Normalizer.compute(PhraseLoader(tmp_path))
    assert from_loader.motion_std.shape == (25,)
    assert np.all(from_loader.motion_std > 0)


def test_constant_channels_keep_unit_std_and_stay_finite() -> None:
    moments = RunningMoments()
    x = np.ones((100, 3))
    x[:, 1] = np.linspace(0, 1, 100)
    x[:, 2] = 7.0 + 1e-9 * np.arange(100)  # near-constant
    moments.update(x)
    mean, std = moments.result(min_std=1e-6)
    assert std[0] == 1.0 and std[2] == 1.0 and std[1] < 1.0
    norm = Normalizer(mean, std, np.zeros(2, np.float32), np.ones(2, np.float32))
    out = norm.normalize_motion(x.astype(np.float32))
    assert np.isfinite(out).all() and np.abs(out[:, 2]).max() < 1e-3


def test_streaming_pass_holds_one_phrase_not_the_corpus(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=10, phrases=4)  # 40 phrases
    # without a cache: data.cache auto would keep the corpus in memory on purpose (it fits the
    # budget); the statistics pass itself must stream
    data = DataConfig(target_frames=256, cache="none")
    ds = PhraseDataset(PhraseLoader(tmp_path, data=data), data)
    corpus_bytes = len(ds) * 256 * (25 + 163) * 4  # what a full float32 copy would take
    tracemalloc.start()
    try:
        Normalizer.compute(ds)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < corpus_bytes / 4


def test_json_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    norm = Normalizer(
        rng.random(25, np.float32),
        rng.random(25, np.float32) + 0.5,
        rng.random(163, np.float32),
        rng.random(163, np.float32) + 0.5,
    )
    path = norm.save(tmp_path / "stats" / "normalizer.json")
    back = Normalizer.load(path)
    for name in ("motion_mean", "motion_std", "audio_mean", "audio_std"):
        np.testing.assert_array_equal(getattr(back, name), getattr(norm, name))
    assert json.loads(path.read_text())["format"] == "cc_motiongen.normalizer"


@pytest.mark.parametrize(
    "patch",
    [
        {"motion_std": [0.0] * 25},
        {"motion_mean": [1.0] * 24},
        {"audio_mean": ["x"] * 163},
        {"format": "other"},
        {"version": 99},
    ],
)
def test_bad_normaliser_documents_are_rejected(tmp_path: Path, patch: dict) -> None:
    doc = Normalizer(np.zeros(25), np.ones(25), np.zeros(163), np.ones(163)).to_dict()
    doc.update(patch)
    path = tmp_path / "n.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError) as info:
        Normalizer.load(path)
    assert info.value.file == str(path)


def test_nan_in_a_normaliser_file_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "n.json"
    text = json.dumps(Normalizer(np.zeros(2), np.ones(2), np.zeros(1), np.ones(1)).to_dict())
    path.write_text(text.replace("[0.0, 0.0]", "[NaN, 0.0]"))
    with pytest.raises(DataError, match="non-finite"):
        Normalizer.load(path)


def test_numpy_time_major_and_torch_channel_first_agree() -> None:
    rng = np.random.default_rng(0)
    norm = Normalizer(rng.random(25), rng.random(25) + 0.5, rng.random(4), rng.random(4) + 0.5)
    x = rng.standard_normal((2, 10, 25)).astype(np.float32)  # (B, T, C)
    by_numpy = norm.normalize_motion(x)
    by_torch = norm.normalize_motion(torch.from_numpy(x).transpose(1, 2))  # (B, C, T)
    np.testing.assert_allclose(by_torch.transpose(1, 2).numpy(), by_numpy, rtol=1e-6)
    np.testing.assert_allclose(norm.denormalize_motion(by_numpy), x, rtol=1e-5, atol=1e-6)
    back = norm.denormalize_audio(norm.normalize_audio(torch.ones(3, 4, 5)))
    torch.testing.assert_close(back, torch.ones(3, 4, 5))


def test_wrong_channel_counts_are_shape_errors() -> None:
    norm = Normalizer(np.zeros(25), np.ones(25), np.zeros(4), np.ones(4))
    with pytest.raises(ShapeError):
        norm.normalize_motion(np.zeros((10, 24)))
    with pytest.raises(ShapeError):
        norm.normalize_audio(torch.zeros(2, 5, 4))  # time-major tensor by mistake
