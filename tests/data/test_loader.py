"""PhraseLoader on real files: index, timing rules, strict checks, hostile archives."""

from __future__ import annotations

import io
import json
import struct
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from phrase_files import (
    AUDIO_FPS,
    audio_arrays,
    motion_array,
    phrase_entry,
    save_npz,
    write_metadata,
    write_raw_corpus,
    write_track,
)

from cc_motiongen.config import AudioConfig, DataConfig, MotionConfig
from cc_motiongen.data.loader import PhraseLoader, PhraseRef
from cc_motiongen.errors import DataError

MiB = 2**20


def one_phrase(root: Path, seconds: float = 2.0, **entry_extra: object) -> Path:
    """A track ``t1`` with phrase ``p0`` (audio + motion) and tempo 120; returns its folder."""
    rng = np.random.default_rng(1)
    folder = root / "t1"
    folder.mkdir(parents=True)
    save_npz(folder / "p0.audio.npz", audio_arrays(round(seconds * AUDIO_FPS), rng))
    np.save(folder / "p0.motion.npy", motion_array(round(seconds * 30), rng))
    write_metadata(
        folder,
        {
            "track_id": "t1",
            "tempo": 120.0,
            "phrases": [phrase_entry("p0", 0.0, seconds, **entry_extra)],
        },
    )
    return folder


def rewrite_audio(folder: Path, **changes: np.ndarray | None) -> None:
    with np.load(folder / "p0.audio.npz", allow_pickle=False) as npz:
        arrays = dict(npz)
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    save_npz(folder / "p0.audio.npz", arrays)


def load_error(root: Path, data: DataConfig = DataConfig(), **kwargs: object) -> DataError:
    loader = PhraseLoader(str(root), data=data, **kwargs)
    with pytest.raises(DataError) as info:
        loader.load(0)
    return info.value


# ---------------------------------------------------------------- index and values


def test_index_lists_every_phrase_sorted_by_track(tmp_path: Path) -> None:
    write_raw_corpus(tmp_path, tracks=3, phrases=2)
    (tmp_path / "README.txt").write_text("not a track")
    (tmp_path / "empty").mkdir()
    loader = PhraseLoader(str(tmp_path))
    assert len(loader) == 6
    assert loader.track_ids == ["track00", "track01", "track02"]
    assert loader.refs[3] == PhraseRef("track01", "p001")


def test_load_returns_the_arrays_that_were_written(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    phrase = PhraseLoader(tmp_path).load(0)
    with np.load(folder / "p0.audio.npz") as npz:
        np.testing.assert_array_equal(phrase.audio.mel, npz["mel"])
        np.testing.assert_array_equal(phrase.audio.onset_strength, npz["onset_strength"])
    np.testing.assert_array_equal(phrase.motion, np.load(folder / "p0.motion.npy"))
    assert phrase.audio.fps == pytest.approx(22050 / 512)
    assert phrase.motion_fps == 30.0
    assert phrase.audio.stack().shape == (86, 163)


def test_float16_and_float64_archives_load(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    rng = np.random.default_rng(0)
    arrays = audio_arrays(86, rng, dtype=np.float16)
    arrays["mel"] = arrays["mel"].astype(">f8")  # big-endian float64 too
    save_npz(folder / "p0.audio.npz", arrays)
    phrase = PhraseLoader(tmp_path).load(0)
    np.testing.assert_array_equal(phrase.audio.mel, arrays["mel"].astype(np.float64))
    assert phrase.audio.mel.dtype.isnative


def test_audio_fps_comes_from_metadata_when_given(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    rewrite_audio(folder, **audio_arrays(100, np.random.default_rng(0)))
    doc = json.loads((folder / "metadata.json").read_text())
    write_metadata(folder, {**doc, "audio_fps": 50.0})
    assert PhraseLoader(tmp_path).load(0).audio.fps == 50.0


def test_audio_fps_falls_back_to_sample_rate_over_hop(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    rewrite_audio(folder, **audio_arrays(125, np.random.default_rng(0)))  # 2 s at 62.5 fps
    audio = AudioConfig(sample_rate=16000, hop_length=256)
    assert PhraseLoader(tmp_path, audio=audio).load(0).audio.fps == 62.5


def test_beat_times_from_the_archive_win_over_metadata(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path, beat_times=[0.1, 0.6, 1.1, 1.6])
    rewrite_audio(folder, beat_times=np.array([0.0, 0.4, 0.8, 1.2, 1.6]))
    phrase = PhraseLoader(tmp_path).load(0)
    np.testing.assert_allclose(phrase.beat_times, [0.0, 0.4, 0.8, 1.2, 1.6])
    np.testing.assert_allclose(phrase.bar_times, [0.0, 1.6])  # every fourth beat


def test_beat_times_from_metadata_when_the_archive_has_none(tmp_path: Path) -> None:
    one_phrase(tmp_path, beat_times=[0.1, 0.6, 1.1, 1.6])
    phrase = PhraseLoader(tmp_path).load(0)
    np.testing.assert_allclose(phrase.beat_times, [0.1, 0.6, 1.1, 1.6])
    np.testing.assert_allclose(phrase.bar_times, [0.1])


def test_even_beat_grid_from_the_phrase_tempo_when_no_beats_are_stored(tmp_path: Path) -> None:
    one_phrase(tmp_path, seconds=4.0, tempo=90.0)  # the phrase tempo beats the track's 120
    phrase = PhraseLoader(tmp_path).load(0)
    period = 60.0 / 90.0
    np.testing.assert_allclose(phrase.beat_times, np.arange(6) * period)
    np.testing.assert_allclose(phrase.bar_times, [0.0, 4 * period])
    assert phrase.tempo == 90.0


def test_tempo_is_estimated_from_beats_when_not_stated(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path, beat_times=[0.0, 0.5, 1.0, 1.5])
    doc = json.loads((folder / "metadata.json").read_text())
    del doc["tempo"]
    write_metadata(folder, doc)
    assert PhraseLoader(tmp_path).load(0).tempo == pytest.approx(120.0)


def test_phrase_without_motion_loads_as_an_inference_condition(tmp_path: Path) -> None:
    write_track(tmp_path, "song", phrases=2, motion=False)
    loader = PhraseLoader(tmp_path)
    assert not loader.has_motion(0)
    phrase = loader.load(1)
    assert phrase.motion is None
    assert phrase.to_condition().features.shape == (86, 163)


def test_zcr_is_required_when_configured_and_ignored_otherwise(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    audio = AudioConfig(include_zcr=True, feature_dim=164)
    assert load_error(tmp_path, audio=audio).key == "zcr"
    rewrite_audio(folder, zcr=np.zeros(86, np.float32))
    assert PhraseLoader(tmp_path, audio=audio).load(0).audio.stack().shape == (86, 164)
    assert PhraseLoader(tmp_path).load(0).audio.zcr is None


# ---------------------------------------------------------------- strict checks


@pytest.mark.parametrize(
    "key", ["mel", "chroma", "mfcc", "rms", "spectral_centroid", "onset_strength"]
)
def test_missing_audio_key_is_named(tmp_path: Path, key: str) -> None:
    rewrite_audio(one_phrase(tmp_path), **{key: None})
    err = load_error(tmp_path)
    assert err.key == key
    assert "lacks required keys" in str(err)


def test_wrong_mel_width_is_named_with_the_expected_shape(tmp_path: Path) -> None:
    rewrite_audio(one_phrase(tmp_path), mel=np.zeros((86, 64), np.float32))
    err = load_error(tmp_path)
    assert (err.key, err.found) == ("mel", (86, 64))
    assert "128" in str(err.expected)


def test_series_of_different_lengths_are_rejected(tmp_path: Path) -> None:
    rewrite_audio(one_phrase(tmp_path), chroma=np.zeros((80, 12), np.float32))
    assert load_error(tmp_path).key == "chroma"


def test_motion_with_wrong_channel_count_is_rejected(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    np.save(folder / "p0.motion.npy", np.zeros((60, 24), np.float32))
    err = load_error(tmp_path)
    assert (err.key, err.found) == ("motion", (60, 24))
    assert PhraseLoader(tmp_path, motion=MotionConfig(channels=24)).load(0).motion.shape == (60, 24)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_audio_is_rejected(tmp_path: Path, value: float) -> None:
    rms = np.ones(86, np.float32)
    rms[40] = value
    rewrite_audio(one_phrase(tmp_path), rms=rms)
    err = load_error(tmp_path)
    assert err.key == "rms"
    assert "non-finite" in str(err)


def test_non_finite_motion_is_rejected(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    motion = np.zeros((60, 25), np.float32)
    motion[3, 7] = np.nan
    np.save(folder / "p0.motion.npy", motion)
    assert load_error(tmp_path).key == "motion"


@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.uint8, np.complex64, np.bool_])
def test_non_float_dtypes_are_rejected(tmp_path: Path, dtype: type) -> None:
    rewrite_audio(one_phrase(tmp_path), rms=np.ones(86, dtype))
    err = load_error(tmp_path)
    assert err.key == "rms"
    assert "float" in str(err.expected)


def forged_npy(descr: str, shape: tuple[int, ...], payload: bytes = b"") -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue() + payload


def test_object_dtype_npy_is_rejected_without_unpickling(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    # A pickle that would run os.system if anything unpickled it.
    payload = b"cos\nsystem\n(S'touch " + str(tmp_path / "pwned").encode() + b"'\ntR."
    (folder / "p0.motion.npy").write_bytes(forged_npy("|O", (1,), payload))
    err = load_error(tmp_path)
    assert "objects" in str(err)
    assert not (tmp_path / "pwned").exists()


def test_structured_dtype_is_rejected(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    arr = np.zeros(60, dtype=[("a", "<f4"), ("b", "<f4")])
    np.save(folder / "p0.motion.npy", arr)
    assert "fields" in str(load_error(tmp_path))


def test_forged_npy_header_claiming_1e12_elements_is_rejected_from_the_header(
    tmp_path: Path,
) -> None:
    folder = one_phrase(tmp_path)
    (folder / "p0.motion.npy").write_bytes(forged_npy("<f4", (10**6, 10**6), b"\0" * 64))
    loader = PhraseLoader(tmp_path)
    tracemalloc.start()
    try:
        with pytest.raises(DataError) as info:
            loader.load(0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "max_array_elements" in str(info.value)
    assert "1000000000000" in str(info.value.found)
    assert peak < 16 * MiB  # the claimed array would be 4 TB


def test_npy_shorter_than_its_header_claims_is_rejected(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    (folder / "p0.motion.npy").write_bytes(forged_npy("<f4", (60, 25), b"\0" * 100))
    assert "does not match its header" in str(load_error(tmp_path))


def test_npz_bomb_is_rejected_before_inflating(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    buffer = io.BytesIO()
    with (
        zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf,
        zf.open("mel.npy", "w", force_zip64=True) as member,
    ):
        member.write(forged_npy("<f4", (16 * MiB, 1)))
        chunk = b"\0" * MiB
        for _ in range(64):  # 64 MiB of zeros, ~64 KiB compressed
            member.write(chunk)
    raw = buffer.getvalue()
    assert len(raw) < MiB
    (folder / "p0.audio.npz").write_bytes(raw)
    loader = PhraseLoader(tmp_path, data=DataConfig(max_npz_bytes=8 * MiB))
    tracemalloc.start()
    try:
        with pytest.raises(DataError) as info:
            loader.load(0)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "expand past the size limit" in str(info.value)
    assert peak < 4 * MiB


def test_npz_member_lying_about_its_size_is_rejected(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    raw = bytearray((folder / "p0.audio.npz").read_bytes())
    central = raw.find(b"PK\x01\x02")  # first central-directory entry
    struct.pack_into("<I", raw, central + 24, 200)  # declare 200 bytes uncompressed
    (folder / "p0.audio.npz").write_bytes(bytes(raw))
    err = load_error(tmp_path)
    assert err.file is not None and err.file.endswith("p0.audio.npz")


def test_unexpected_npz_member_is_rejected(tmp_path: Path) -> None:
    rewrite_audio(one_phrase(tmp_path), colour=np.zeros(3, np.float32))
    err = load_error(tmp_path)
    assert err.key == "colour.npy"


@pytest.mark.parametrize("junk", [b"", b"PK\x03\x04garbage", b"\x93NUMPY" + b"\xff" * 50])
def test_garbage_archives_are_data_errors(tmp_path: Path, junk: bytes) -> None:
    folder = one_phrase(tmp_path)
    (folder / "p0.audio.npz").write_bytes(junk)
    assert load_error(tmp_path).file.endswith("p0.audio.npz")


def test_audio_and_motion_durations_must_agree(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    np.save(folder / "p0.motion.npy", motion_array(90, np.random.default_rng(0)))  # 3 s
    err = load_error(tmp_path)
    assert "durations disagree" in str(err)
    assert PhraseLoader(tmp_path, data=DataConfig(duration_tolerance_s=2.0)).load(0) is not None


def test_audio_must_match_the_metadata_duration(tmp_path: Path) -> None:
    rewrite_audio(one_phrase(tmp_path), **audio_arrays(200, np.random.default_rng(0)))
    assert "phrase duration" in str(load_error(tmp_path))


def test_archive_beat_times_must_be_sorted_and_inside(tmp_path: Path) -> None:
    folder = one_phrase(tmp_path)
    rewrite_audio(folder, beat_times=np.array([0.5, 0.2]))
    assert load_error(tmp_path).key == "beat_times"
    rewrite_audio(folder, beat_times=np.array([0.5, 7.0]))
    assert "phrase start" in str(load_error(tmp_path))


def test_missing_audio_file_is_a_data_error(tmp_path: Path) -> None:
    (one_phrase(tmp_path) / "p0.audio.npz").unlink()
    assert "missing" in str(load_error(tmp_path))


def test_symlink_leaving_the_root_is_refused(tmp_path: Path) -> None:
    root = tmp_path / "root"
    folder = one_phrase(root)
    outside = tmp_path / "secret.npy"
    np.save(outside, motion_array(60, np.random.default_rng(0)))
    (folder / "p0.motion.npy").unlink()
    (folder / "p0.motion.npy").symlink_to(outside)
    assert "leaves the data root" in str(load_error(root))


def test_files_over_the_size_limit_are_refused_before_reading(tmp_path: Path) -> None:
    one_phrase(tmp_path)
    err = load_error(tmp_path, data=DataConfig(max_npz_bytes=10_000))
    assert "larger than the configured limit" in str(err)
    with pytest.raises(DataError, match="larger than"):
        PhraseLoader(tmp_path, data=DataConfig(max_metadata_bytes=10))


def test_missing_root_is_a_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not a folder"):
        PhraseLoader(tmp_path / "nope")


def test_files_from_the_shared_writer_load_unchanged(tmp_path: Path) -> None:
    """Contract with data/writer.py: what it writes, the loader reads back exactly."""
    from cc_motiongen.data.writer import PhraseRecord
    from cc_motiongen.data.writer import write_track as writer_write_track
    from cc_motiongen.types import AudioFeatures

    rng = np.random.default_rng(3)
    arrays = audio_arrays(86, rng)
    features = AudioFeatures(**arrays, fps=AUDIO_FPS)
    motion = motion_array(60, rng)
    beats = np.array([0.0, 0.5, 1.0, 1.5, 1.99])
    records = [
        PhraseRecord("a0", 10.0, 12.0, 1, features, motion, beats, tempo=120.0, section="intro"),
        PhraseRecord("a1", 12.0, 14.0, 1, features, None, None),
    ]
    writer_write_track(
        tmp_path,
        "w1",
        records,
        tempo=118.0,
        audio_fps=AUDIO_FPS,
        motion_fps=30.0,
        style="house",
        key="A",
        mode="minor",
    )
    loader = PhraseLoader(tmp_path)
    first, second = loader.load(0), loader.load(1)
    np.testing.assert_array_equal(first.audio.stack(), features.stack())
    np.testing.assert_array_equal(first.motion, motion)
    np.testing.assert_allclose(first.beat_times, beats)
    np.testing.assert_allclose(first.bar_times, [0.0, 1.99])
    assert (first.tempo, first.section, first.style, first.key) == (120.0, "intro", "house", "A")
    assert second.motion is None and second.tempo == 118.0
    np.testing.assert_allclose(second.beat_times, np.arange(0.0, 2.0 - 1e-9, 60 / 118.0))


def test_a_root_of_another_fsspec_protocol_loads_the_same_arrays(tmp_path: Path) -> None:
    import fsspec

    local = write_raw_corpus(tmp_path / "corpus", tracks=2, phrases=1)
    memory = fsspec.filesystem("memory")
    memory.put(str(local), "/loader-corpus", recursive=True)
    try:
        remote, here = PhraseLoader("memory://loader-corpus"), PhraseLoader(str(local))
        assert remote.refs == here.refs and len(here) == 2
        for i in range(len(here)):
            a, b = remote.load(i), here.load(i)
            np.testing.assert_array_equal(a.audio.stack(), b.audio.stack())
            np.testing.assert_array_equal(a.motion, b.motion)
    finally:
        memory.rm("/loader-corpus", recursive=True)
