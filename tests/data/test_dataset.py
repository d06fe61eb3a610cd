"""PhraseDataset: layout, one-clock resampling, caches, augmentation, load-error fallback."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import librosa
import numpy as np
import pytest
import torch
from phrase_files import (
    AUDIO_FPS,
    audio_arrays,
    phrase_entry,
    save_npz,
    write_metadata,
    write_raw_corpus,
)

from cc_motiongen.config import AudioConfig, DataConfig
from cc_motiongen.contract import time_derivative
from cc_motiongen.data.augment import AudioLayout, PreparedPhrase, scale_energy, time_stretch
from cc_motiongen.data.dataset import PhraseDataset, collate_phrases
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import DataError
from cc_motiongen.types import AudioFeatures, MotionDim

FRAMES = 32


def dataset(root: Path, **data_fields: object) -> PhraseDataset:
    data = DataConfig(target_frames=FRAMES, **data_fields)
    return PhraseDataset(PhraseLoader(root, data=data), data)


def corrupt(root: Path, loader_indices: list[int]) -> list[str]:
    loader = PhraseLoader(root)
    names = []
    for i in loader_indices:
        ref = loader.refs[i]
        (root / ref.track_id / f"{ref.phrase_id}.audio.npz").write_bytes(b"not a zip")
        names.append(f"{ref.track_id}/{ref.phrase_id}")
    return names


def test_items_are_channel_first_float32_at_target_frames(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=2, phrases=2)
    item = dataset(tmp_path)[1]
    assert item["motion"].shape == (25, FRAMES) and item["motion"].dtype == torch.float32
    assert item["audio"].shape == (163, FRAMES) and item["audio"].dtype == torch.float32
    assert (item["track_id"], item["phrase_id"], item["index"]) == ("track00", "p001", 1)
    assert item["tempo"] == 120.0
    np.testing.assert_allclose(item["beat_times"], [0.0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(item["bar_times"], [0.0])
    assert item["fps"] == pytest.approx(FRAMES / 2.0)


def test_audio_and_motion_are_resampled_on_one_clock(tmp_path: Path) -> None:
    """A ramp in time written at 30 fps (motion) and 43.07 fps (audio) comes out identical."""
    folder = tmp_path / "t1"
    folder.mkdir()
    audio = audio_arrays(86, np.random.default_rng(0))
    audio["rms"] = (np.arange(86) / AUDIO_FPS).astype(np.float32)  # rms(t) = t
    save_npz(folder / "p0.audio.npz", audio)
    motion = np.zeros((60, 25), np.float32)
    motion[:, 0] = np.arange(60) / 30.0  # x(t) = t
    np.save(folder / "p0.motion.npy", motion)
    write_metadata(folder, {"track_id": "t1", "phrases": [phrase_entry("p0", 0.0, 2.0)]})
    item = dataset(tmp_path)[0]
    grid = np.arange(FRAMES) * 2.0 / FRAMES
    np.testing.assert_allclose(item["motion"][0].numpy(), grid, atol=1e-6)
    np.testing.assert_allclose(item["audio"][AudioFeatures.RMS].numpy(), grid, atol=1e-6)


def test_collate_stacks_tensors_and_lists_times(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=2, phrases=2)
    ds = dataset(tmp_path)
    batch = collate_phrases([ds[i] for i in range(3)])
    assert batch["motion"].shape == (3, 25, FRAMES)
    assert batch["audio"].shape == (3, 163, FRAMES)
    assert batch["tempo"].shape == (3,) and batch["index"].tolist() == [0, 1, 2]
    assert batch["track_id"] == ["track00", "track00", "track01"]
    assert len(batch["beat_times"]) == 3 and isinstance(batch["beat_times"][0], np.ndarray)


def test_normalizer_is_applied_per_channel(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=2, phrases=2)
    ds = dataset(tmp_path)
    norm = Normalizer.compute(ds)
    item = ds.with_normalizer(norm)[2]
    raw = ds.prepared(2)
    np.testing.assert_allclose(
        item["motion"].numpy().T,
        (raw.motion - norm.motion_mean) / norm.motion_std,
        rtol=1e-5,
        atol=1e-5,
    )
    np.testing.assert_allclose(
        item["audio"].numpy().T,
        (raw.audio - norm.audio_mean) / norm.audio_std,
        rtol=1e-5,
        atol=1e-5,
    )


def test_constructor_touches_no_file(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path / "data", tracks=1, phrases=2)
    before = sorted(p.as_posix() for p in tmp_path.rglob("*"))
    dataset(tmp_path / "data", cache="disk", cache_dir=str(tmp_path / "cache"))
    assert sorted(p.as_posix() for p in tmp_path.rglob("*")) == before


# ---------------------------------------------------------------- caches


def delete_archives(root: Path) -> None:
    for path in root.rglob("*.npz"):
        path.unlink()


def test_memory_cache_serves_the_second_epoch_without_files(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=2, phrases=3)
    ds = dataset(tmp_path, cache="memory")
    first = [ds[i]["audio"] for i in range(len(ds))]
    delete_archives(tmp_path)
    second = [ds[i]["audio"] for i in range(len(ds))]
    assert all(torch.equal(a, b) for a, b in zip(first, second, strict=True))
    assert ds.error_count == 0


def test_disk_cache_serves_a_new_process_without_audio_archives(tmp_path: Path) -> None:
    root, cache = tmp_path / "data", tmp_path / "cache"
    write_raw_corpus(root, tracks=2, phrases=3)
    first = dataset(root, cache="disk", cache_dir=str(cache))
    items = [first[i] for i in range(len(first))]
    assert len(list(cache.glob("*.npz"))) == len(first)
    second = dataset(root, cache="disk", cache_dir=str(cache))  # indexes before the deletion
    delete_archives(root)
    for i, item in enumerate(items):
        again = second[i]
        assert torch.equal(item["motion"], again["motion"])
        assert torch.equal(item["audio"], again["audio"])
        np.testing.assert_array_equal(item["beat_times"], again["beat_times"])
    assert second.error_count == 0


def test_disk_cache_is_invalidated_when_a_file_changes(tmp_path: Path) -> None:
    root, cache = tmp_path / "data", tmp_path / "cache"
    write_raw_corpus(root, tracks=1, phrases=1)
    before = dataset(root, cache="disk", cache_dir=str(cache))[0]["audio"]
    save_npz(root / "track00" / "p000.audio.npz", audio_arrays(87, np.random.default_rng(9)))
    after = dataset(root, cache="disk", cache_dir=str(cache))[0]["audio"]
    assert not torch.equal(before, after)
    assert len(list(cache.glob("*.npz"))) == 2


def test_corrupt_disk_cache_entry_is_recomputed(tmp_path: Path) -> None:
    root, cache = tmp_path / "data", tmp_path / "cache"
    write_raw_corpus(root, tracks=1, phrases=1)
    expected = dataset(root, cache="disk", cache_dir=str(cache))[0]["audio"]
    for entry in cache.glob("*.npz"):
        entry.write_bytes(b"junk")
    assert torch.equal(dataset(root, cache="disk", cache_dir=str(cache))[0]["audio"], expected)


# ---------------------------------------------------------------- load errors


def test_five_percent_corrupt_phrases_are_tolerated_and_counted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    write_raw_corpus(tmp_path, tracks=4, phrases=5)  # 20 phrases
    (bad,) = corrupt(tmp_path, [7])
    ds = dataset(tmp_path)
    with caplog.at_level(logging.WARNING, logger="cc_motiongen.data.dataset"):
        items = [ds[i] for i in range(len(ds))]
    assert ds.error_count == 1 and list(ds.failed) == [bad]
    assert f"{items[7]['track_id']}/{items[7]['phrase_id']}" != bad  # another sample came back
    assert items[7]["index"] == 8
    assert bad.split("/")[1] in caplog.text


def test_twenty_percent_corrupt_phrases_stop_with_a_clear_error(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=4, phrases=5)
    corrupt(tmp_path, [1, 6, 11, 16])
    ds = dataset(tmp_path)
    with pytest.raises(DataError, match="max_error_fraction") as info:
        for i in range(len(ds)):
            ds[i]
    assert "fix the corpus" in str(info.value)
    assert ds.error_count == 2  # stopped as soon as 2 / 20 > 5 %


def test_zero_error_budget_stops_at_the_first_failure(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=1, phrases=3)
    corrupt(tmp_path, [0])
    with pytest.raises(DataError, match="1 of 3"):
        dataset(tmp_path, max_error_fraction=0.0)[0]


# ---------------------------------------------------------------- augmentation


def augmenting(root: Path, train: bool = True) -> PhraseDataset:
    data = DataConfig(
        target_frames=FRAMES, time_stretch=0.2, energy_scale=0.3, motion_noise_std=0.1
    )
    return PhraseDataset(PhraseLoader(root, data=data), data, train=train)


def test_augmentation_is_a_pure_function_of_the_sample_seed(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=1, phrases=2)
    ds = augmenting(tmp_path)
    a, b, c = ds[(1, 42)], ds[(1, 42)], ds[(1, 43)]
    assert torch.equal(a["motion"], b["motion"]) and torch.equal(a["audio"], b["audio"])
    assert not torch.equal(a["motion"], c["motion"])
    plain = ds[1]
    assert not torch.equal(a["audio"], plain["audio"])
    assert torch.equal(augmenting(tmp_path, train=False)[(1, 42)]["audio"], plain["audio"])


def ramp_phrase(frames: int = 64, fps: float = 32.0) -> PreparedPhrase:
    t = np.arange(frames) / fps
    motion = np.zeros((frames, 25), np.float32)
    motion[:, 0] = t  # position x(t) = t
    motion[:, 3] = 1.0  # velocity x = dx/dt
    motion[:, 13] = 2.0  # angular velocity
    return PreparedPhrase(
        motion,
        np.zeros((frames, 163), np.float32),
        120.0,
        np.array([0.0, 0.5, 1.0, 1.5]),
        np.array([0.0]),
        fps,
        frames / fps,
    )


def test_time_stretch_keeps_the_latent_contract_and_moves_beats() -> None:
    out = time_stretch(ramp_phrase(), factor=1.25, crop_start=0.0)
    assert out.motion.shape == (64, 25)
    velocity = time_derivative(out.motion[:, MotionDim.POSITION], out.fps)
    np.testing.assert_allclose(velocity[:, 0], 0.8, atol=1e-4)
    np.testing.assert_allclose(out.motion[:, 3], 0.8, atol=1e-6)  # rescaled channel agrees
    np.testing.assert_allclose(out.motion[:, 13], 1.6, atol=1e-6)
    np.testing.assert_allclose(out.beat_times, [0.0, 0.625, 1.25, 1.875])
    assert out.tempo == pytest.approx(96.0)


def test_time_stretch_crop_shifts_the_beats_with_the_window() -> None:
    out = time_stretch(ramp_phrase(), factor=1.25, crop_start=1.0)  # 16 frames = 0.5 s in
    np.testing.assert_allclose(out.beat_times, [0.125, 0.75, 1.375])
    assert out.motion[0, 0] == pytest.approx(0.4, abs=1e-6)  # content from 0.5 s / 1.25


def test_time_compression_pads_with_the_last_frame() -> None:
    out = time_stretch(ramp_phrase(), factor=0.8, crop_start=0.5)
    assert out.motion.shape == (64, 25)
    np.testing.assert_array_equal(out.motion[-1], out.motion[-5])
    assert out.tempo == pytest.approx(150.0)


def librosa_features(y: np.ndarray, sr: int = 22050) -> np.ndarray:
    """Stacked (T, 163) features computed like data/features.py, independently."""
    magnitude = np.abs(librosa.stft(y, n_fft=2048, hop_length=512))
    mel_db = librosa.power_to_db(librosa.feature.melspectrogram(S=magnitude**2, sr=sr))
    columns = [
        mel_db.T,
        librosa.feature.chroma_stft(S=magnitude**2, sr=sr).T,
        librosa.feature.mfcc(S=mel_db, n_mfcc=20).T,
        librosa.feature.rms(S=magnitude, frame_length=2048)[0][:, None],
        librosa.feature.spectral_centroid(S=magnitude, sr=sr)[0][:, None],
        librosa.onset.onset_strength(S=mel_db, sr=sr)[:, None],
    ]
    return np.concatenate(columns, axis=1)


def test_energy_scaling_matches_librosa_on_a_louder_signal() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(22050) / 22050
    y = 0.05 * rng.standard_normal(t.size) + 0.2 * np.sin(2 * np.pi * 440 * t)
    gain = 1.7
    layout = AudioLayout.from_config(AudioConfig())
    quiet, loud = librosa_features(y), librosa_features(gain * y)
    scaled = scale_energy(quiet, gain, layout, "db", mfcc0=True)
    np.testing.assert_allclose(scaled[:, layout.rms], loud[:, layout.rms], rtol=1e-4)
    np.testing.assert_allclose(scaled[:, layout.mel], loud[:, layout.mel], atol=1e-3)
    np.testing.assert_allclose(scaled[:, layout.mfcc], loud[:, layout.mfcc], atol=1e-2)
    # gain-invariant features are left alone, and librosa agrees that they do not change
    for cols in (layout.chroma, slice(layout.centroid, layout.onset + 1)):
        np.testing.assert_array_equal(scaled[:, cols], quiet[:, cols])
        np.testing.assert_allclose(loud[:, cols], quiet[:, cols], rtol=1e-3, atol=1e-3)


def test_energy_scaling_of_a_power_mel_uses_the_squared_gain() -> None:
    rng = np.random.default_rng(1)
    y = 0.1 * rng.standard_normal(22050)
    power = librosa.feature.melspectrogram(y=y, sr=22050).T
    loud = librosa.feature.melspectrogram(y=2.0 * y, sr=22050).T
    audio = np.zeros((power.shape[0], 163))
    audio[:, :128] = power
    layout = AudioLayout.from_config(AudioConfig())
    out = scale_energy(audio, 2.0, layout, "power", mfcc0=False)
    np.testing.assert_allclose(out[:, :128], loud, rtol=1e-4)
    np.testing.assert_array_equal(out[:, layout.mfcc], 0.0)


def test_energy_columns_follow_the_audio_config() -> None:
    audio = AudioConfig(n_mels=64, feature_dim=99)
    layout = AudioLayout.from_config(audio)
    x = np.ones((4, 99))
    out = scale_energy(x, 2.0, layout, "db", mfcc0=False)
    assert layout.rms == 96
    np.testing.assert_allclose(out[:, 96], 2.0)
    np.testing.assert_allclose(out[:, :64], 1.0 + 20 * np.log10(2.0))
    np.testing.assert_array_equal(out[:, 64:96], 1.0)


def test_dataset_with_json_metadata_and_beat_override(tmp_path: Path) -> None:
    folder = tmp_path / "t1"
    write_raw_corpus(tmp_path, tracks=1, phrases=1)
    folder = tmp_path / "track00"
    doc = json.loads((folder / "metadata.json").read_text())
    doc["phrases"][0]["beat_times"] = [0.25, 0.75, 1.25, 1.75]
    write_metadata(folder, doc)
    item = dataset(tmp_path)[0]
    np.testing.assert_allclose(item["beat_times"], [0.25, 0.75, 1.25, 1.75])
