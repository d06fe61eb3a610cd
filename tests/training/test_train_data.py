"""The seeded training sets: the split by track, augmentation, and per-sample draws by key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from cc_motiongen.config import load_settings
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.errors import DataError
from cc_motiongen.training.data_order import STREAM_TRAIN, ResumableOrder, sample_seed
from cc_motiongen.training.train_data import (
    SeededDiffusionSamples,
    batch_loader,
    prepare_train_data,
)
from corpus import write_corpus


def _without_motion(root: Path, track: str) -> None:
    for path in (root / track).glob("*.motion.npy"):
        path.unlink()  # an inference-only track: audio alone


def test_per_sample_draws_are_identical_for_the_same_key(corpus: Path) -> None:
    settings = load_settings(data={"target_frames": 16, "time_stretch": 0.2})
    data = prepare_train_data(str(corpus), settings)
    key = (2, sample_seed(0, STREAM_TRAIN, 4, 2))
    a, b = data.train[key], data.train[key]
    for name in ("motion", "audio", "noise", "t"):
        assert torch.equal(a[name], b[name]), name
    assert a["drop"] == b["drop"]
    other = data.train[(2, sample_seed(0, STREAM_TRAIN, 5, 2))]
    assert not torch.equal(a["noise"], other["noise"])
    assert isinstance(data.train, SeededDiffusionSamples)


def test_the_split_is_by_track_and_leaves_out_tracks_without_motion(tmp_path: Path) -> None:
    root = write_corpus(tmp_path, tracks=5, phrases=4)
    _without_motion(root, "track04")
    settings = load_settings(data={"target_frames": 16, "val_fraction": 0.25})
    data = prepare_train_data(str(root), settings)
    assert data.val is not None
    refs = PhraseLoader(root, settings.audio, settings.data, settings.motion).refs
    tracks = [
        {refs[i].track_id for i in split.base.indices}  # type: ignore[attr-defined]
        for split in (data.train, data.val)
    ]
    assert tracks[0].isdisjoint(tracks[1]) and "track04" not in tracks[0] | tracks[1]
    assert len(data.train) + len(data.val) == 16
    assert (data.motion_channels, data.audio_channels) == (25, 163)


def test_training_items_are_augmented_and_validation_items_are_not(tmp_path: Path) -> None:
    root = write_corpus(tmp_path, tracks=4, phrases=3)
    settings = load_settings(
        data={"target_frames": 16, "val_fraction": 0.25, "energy_scale": 0.5},
        training={"seed": 1},
    )
    data = prepare_train_data(str(root), settings)
    keys = list(ResumableOrder(len(data.train), seed=1, stop=4))
    batch = next(iter(batch_loader(data.train, keys, 4, seed=1, workers=0, pin=False)))
    assert batch["motion"].shape == (4, 25, 16) and batch["audio"].shape == (4, 163, 16)
    assert batch["t"].shape == (4,) and batch["drop"].dtype == torch.bool
    position = int(batch["index"][0])
    plain = data.train.base[position]
    assert not np.array_equal(plain["audio"].numpy(), batch["audio"][0].numpy())
    assert data.val is not None and not data.val.augment


def test_a_corpus_without_motion_is_a_data_error(tmp_path: Path) -> None:
    root = write_corpus(tmp_path, tracks=1, phrases=2)
    _without_motion(root, "track00")
    with pytest.raises(DataError, match="no phrase with motion"):
        prepare_train_data(str(root), load_settings(data={"target_frames": 16}))
