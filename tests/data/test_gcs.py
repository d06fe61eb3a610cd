"""PhraseLoader over gs:// against a real GCS emulator on 127.0.0.1 (real gcsfs and clients)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from phrase_files import write_raw_corpus, write_track

from cc_motiongen.config import DataConfig
from cc_motiongen.data.dataset import PhraseDataset
from cc_motiongen.data.loader import PhraseLoader, PhraseRef
from cc_motiongen.errors import DataError
from cc_motiongen.storage import storage_options
from gcs_emulator import create_bucket, gcs_emulator, storage_client, upload_folder

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_raw_corpus(tmp_path_factory.mktemp("gcs") / "corpus", tracks=2, phrases=2)
    write_track(root, "song", phrases=1, motion=False)
    return root


def test_gcs_corpus_loads_the_same_arrays_as_the_local_copy(corpus: Path) -> None:
    with gcs_emulator() as host:
        assert host.startswith("http://127.0.0.1:")
        assert os.environ["STORAGE_EMULATOR_HOST"] == host
        assert storage_options("gs://b/p") == {"token": "anon", "endpoint_url": host}
        create_bucket(host, "corpus")
        upload_folder(host, corpus, "corpus", "runs/v1")
        remote, local = PhraseLoader("gs://corpus/runs/v1"), PhraseLoader(str(corpus))
        assert remote.refs == local.refs and remote.track_ids == local.track_ids
        for i in range(len(local)):
            a, b = remote.load(i), local.load(i)
            np.testing.assert_array_equal(a.audio.stack(), b.audio.stack())
            np.testing.assert_array_equal(a.beat_times, b.beat_times)
            if b.motion is None:
                assert a.motion is None
            else:
                np.testing.assert_array_equal(a.motion, b.motion)
        data = DataConfig(target_frames=16)
        item = PhraseDataset(PhraseLoader("gs://corpus/runs/v1", data=data), data)[0]
        assert item["motion"].shape == (25, 16) and item["motion"].dtype == torch.float32
    assert "STORAGE_EMULATOR_HOST" not in os.environ or os.environ["STORAGE_EMULATOR_HOST"] != host


def test_gcs_errors_are_typed_and_name_the_object(corpus: Path) -> None:
    with gcs_emulator() as host:
        create_bucket(host, "broken")
        upload_folder(host, corpus, "broken", "c")
        bucket = storage_client(host).bucket("broken")
        bucket.blob("c/track00/p000.audio.npz").delete()
        bucket.blob("c/track01/p001.motion.npy").upload_from_string(b"\x93NUMPY garbage")
        loader = PhraseLoader("gs://broken/c")
        with pytest.raises(DataError, match="missing") as missing:
            loader.load(loader.refs.index(PhraseRef("track00", "p000")))
        assert missing.value.file == "broken/c/track00/p000.audio.npz"
        with pytest.raises(DataError) as garbage:
            loader.load(loader.refs.index(PhraseRef("track01", "p001")))
        assert garbage.value.key == "motion"
        with pytest.raises(DataError, match="not a folder"):
            PhraseLoader("gs://broken/nothing-here")
