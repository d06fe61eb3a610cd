"""The NumPy/SciPy front end against librosa's own functions, on a real recording and on
synthetic music: the same features (the bundled model was trained on librosa's), the same
beats, and no numba anywhere on the path of ``analyze_audio``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import librosa
import numpy as np
import pytest
import soundfile as sf

from cc_motiongen.config import AudioConfig
from cc_motiongen.data import beat_tracker, spectral
from cc_motiongen.data.features import compute_features
from cc_motiongen.data.synthetic import synth_music
from cc_motiongen.data.tempo import onset_envelopes
from real_data import shared_data

SR = 22050
REAL_SONG = "Kevin_MacLeod_-_Vibe_Ace.ogg"
REAL_SECONDS = 40.0
# |ours - librosa's| per channel group, as a fraction of that group's standard deviation over
# the recording. float32 STFTs in a different summation order differ by ~1e-6 relative; the
# log of a near-zero power amplifies that only on the 80 dB floor.
GROUP_TOLERANCE = 1e-3


@pytest.fixture(scope="module")
def real_song() -> np.ndarray:
    """40 s of a real recording at 22 050 Hz, mono, as the front end reads it."""
    data, rate = sf.read(shared_data("music") / REAL_SONG, dtype="float32", always_2d=True)
    mono = data.mean(axis=1)[: int(REAL_SECONDS * rate)]
    return librosa.resample(mono, orig_sr=rate, target_sr=SR)


def librosa_features(y: np.ndarray, audio: AudioConfig) -> dict[str, np.ndarray]:
    """The 163 channels exactly as the front end computed them with librosa (until this
    module's functions replaced it), groups ``(T, C)``."""
    magnitude = np.abs(librosa.stft(y, n_fft=audio.n_fft, hop_length=audio.hop_length))
    power = magnitude**2
    sr, n_fft = audio.sample_rate, audio.n_fft
    log_mel = librosa.power_to_db(
        librosa.feature.melspectrogram(S=power, sr=sr, n_fft=n_fft, n_mels=audio.n_mels)
    )
    return {
        "mel": log_mel.T,
        "chroma": librosa.feature.chroma_stft(
            S=power, sr=sr, n_fft=n_fft, n_chroma=audio.n_chroma, tuning=0.0
        ).T,
        "mfcc": librosa.feature.mfcc(S=log_mel, n_mfcc=audio.n_mfcc).T,
        "rms": librosa.feature.rms(S=magnitude, frame_length=n_fft)[0],
        "spectral_centroid": librosa.feature.spectral_centroid(S=magnitude, sr=sr, n_fft=n_fft)[0],
        "onset_strength": librosa.onset.onset_strength(
            S=log_mel, sr=sr, n_fft=n_fft, hop_length=audio.hop_length
        ),
        "zcr": librosa.feature.zero_crossing_rate(
            y, frame_length=n_fft, hop_length=audio.hop_length
        )[0],
    }


@pytest.mark.parametrize("source", ["real", "synthetic"])
def test_every_channel_group_matches_librosa(source: str, real_song: np.ndarray) -> None:
    audio = AudioConfig(include_zcr=True, feature_dim=AudioConfig().feature_dim + 1)
    y = real_song if source == "real" else synth_music(4, 127.0, 20.0, SR)[0]
    ours = compute_features(y, audio)
    theirs = librosa_features(y, audio)
    assert ours.stack().shape == (1 + y.size // audio.hop_length, 164)
    assert ours.fps == audio.fps
    for name, reference in theirs.items():
        mine = np.asarray(getattr(ours, name), dtype=np.float64)
        reference = np.asarray(reference, dtype=np.float64)
        assert mine.shape == reference.shape, name
        worst = np.max(np.abs(mine - reference)) / max(float(reference.std()), 1e-12)
        assert worst < GROUP_TOLERANCE, f"{name}: max |diff| / std = {worst:.2e}"


def test_the_filter_banks_are_librosas() -> None:
    mel = librosa.filters.mel(sr=SR, n_fft=2048, n_mels=128)
    chroma = librosa.filters.chroma(sr=SR, n_fft=2048, n_chroma=12, tuning=0.0)
    np.testing.assert_allclose(spectral.mel_filters(SR, 2048, 128), mel, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(
        spectral.chroma_filters(SR, 2048, 12, 0.0), chroma, rtol=1e-5, atol=1e-9
    )


def test_resampling_is_librosas(real_song: np.ndarray) -> None:
    y = real_song[: 5 * SR]
    ours = spectral.resample(y, SR, 44100)
    theirs = librosa.resample(y, orig_sr=SR, target_sr=44100)
    assert ours.shape == theirs.shape and ours.dtype == theirs.dtype
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


@pytest.mark.parametrize("source", ["real", "synthetic"])
def test_dynamic_programming_beats_are_librosas(source: str, real_song: np.ndarray) -> None:
    audio = AudioConfig()
    y = real_song if source == "real" else synth_music(9, 103.0, 30.0, SR)[0]
    envelope = onset_envelopes(y, audio).full.astype(np.float64)
    fps = audio.sample_rate / audio.beat_hop_length
    for bpm in (96.0, 121.5, 140.0):
        _, theirs = librosa.beat.beat_track(
            onset_envelope=envelope,
            sr=audio.sample_rate,
            hop_length=audio.beat_hop_length,
            bpm=bpm,
            tightness=audio.beat_tightness,
            trim=False,
        )
        ours = beat_tracker.track(envelope, fps, bpm, audio.beat_tightness)
        np.testing.assert_array_equal(ours, theirs)
        assert ours.size > REAL_SECONDS * bpm / 60 * 0.5  # a real track, not an empty one


def test_a_silent_envelope_has_no_beats() -> None:
    assert beat_tracker.track(np.zeros(500), 172.0, 120.0, 800.0).size == 0


def test_analysis_imports_no_jit_compiler(tmp_path: Path) -> None:
    """A fresh process analyses a song with librosa and numba never imported: nothing to
    compile, no cache to share between processes (``NUMBA_CACHE_DIR`` is left empty)."""
    song = tmp_path / "song.wav"
    sf.write(song, synth_music(2, 118.0, 6.0, SR)[0], SR)
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    code = (
        "import json, sys; from cc_motiongen.config import AudioConfig;"
        "from cc_motiongen.data.features import analyze_audio;"
        f"a = analyze_audio({str(song)!r}, AudioConfig());"
        "print(json.dumps({'tempo': a.tempo, 'jit': sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('numba', 'librosa', 'llvmlite'))}))"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    record = json.loads(done.stdout)
    assert record["jit"] == []
    assert abs(record["tempo"] - 118.0) < 2.0
    assert list(cache.iterdir()) == []


def test_three_cold_runs_in_parallel_then_a_fourth_all_succeed(tmp_path: Path) -> None:
    """With an empty ``NUMBA_CACHE_DIR`` (a fresh install), three ``featurize`` at once, then a
    fourth: nothing is compiled or cached, so no run can corrupt another's."""
    song = tmp_path / "song.ogg"
    sf.write(song, synth_music(5, 124.0, 8.0, SR)[0], SR, format="OGG", subtype="VORBIS")
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}

    def start(k: int) -> subprocess.Popen[str]:
        cmd = [sys.executable, "-m", "cc_motiongen", "featurize", str(song),
               "--out", str(tmp_path / f"corpus{k}")]  # fmt: skip
        return subprocess.Popen(
            cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )

    parallel = [start(k) for k in range(3)]
    codes = [p.wait(timeout=600) for p in parallel]
    fourth = start(3)
    codes.append(fourth.wait(timeout=600))
    assert codes == [0, 0, 0, 0]
    metadata = [(tmp_path / f"corpus{k}" / "song" / "metadata.json").read_bytes() for k in range(4)]
    assert len(set(metadata)) == 1  # the same analysis four times
    assert list(cache.iterdir()) == []
