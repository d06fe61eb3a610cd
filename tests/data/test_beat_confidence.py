"""Beat confidence (data/tempo.py, step 7): a real loop has a steady beat, noise has none.

The level ``audio.min_beat_confidence`` (0.06) was calibrated on every loop and song of
``../shared/data`` (0.085-0.78, whole files) against white, pink and brown noise and
speech-like syllable trains (0.021-0.042); docs/data.md states the figures.
"""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.config import AudioConfig
from cc_motiongen.data.features import analyze_audio, analyze_signal
from cc_motiongen.data.tempo import track_beats
from real_data import shared_data

AUDIO = AudioConfig()


def test_a_real_loop_has_a_steady_beat() -> None:
    song = analyze_audio(shared_data("loops") / "loop_garzul.flac", AUDIO, progress=False)
    assert song.beat_confidence >= 5 * AUDIO.min_beat_confidence  # measured 0.63
    assert 0.0 <= song.beat_confidence <= 1.0


def test_white_noise_has_no_steady_beat() -> None:
    y = np.random.default_rng(0).normal(0.0, 0.1, AUDIO.sample_rate * 20).astype(np.float32)
    track = track_beats(y, AUDIO)
    assert track.confidence < AUDIO.min_beat_confidence  # measured 0.025
    # the tracker still reports a tempo (what the confidence is there to qualify)
    assert AUDIO.min_bpm <= track.tempo <= AUDIO.max_bpm


def test_speech_like_syllables_have_no_steady_beat() -> None:
    """Voiced syllables of random length and random pauses: onsets, but no period."""
    rng, sr = np.random.default_rng(1), AUDIO.sample_rate
    y, t = np.zeros(sr * 20), 0
    while t < y.size:
        length, gap = int(rng.uniform(0.08, 0.35) * sr), int(rng.exponential(0.12) * sr)
        times, f0 = np.arange(length) / sr, rng.uniform(100, 220)
        syllable = sum(np.sin(2 * np.pi * f0 * k * times) / k for k in range(1, 12))
        syllable = (syllable + 0.3 * rng.normal(0, 1, length)) * np.hanning(length)
        end = min(y.size, t + length)
        y[t:end] += syllable[: end - t] * rng.uniform(0.3, 1.0)
        t = end + gap
    song = analyze_signal((y / np.abs(y).max() / 2).astype(np.float32), AUDIO, progress=False)
    assert song.beat_confidence < AUDIO.min_beat_confidence


@pytest.mark.parametrize("level", [-0.1, 1.5])
def test_level_is_a_fraction(level: float) -> None:
    with pytest.raises(ValueError, match="min_beat_confidence"):
        AudioConfig(min_beat_confidence=level)


def _seconds(n: float) -> np.ndarray:
    return np.arange(int(n * AUDIO.sample_rate)) / AUDIO.sample_rate


TONES = {  # no onsets: their envelopes are leakage and slow swells, whose comb reads high
    "a 1 kHz tone": 0.3 * np.sin(2 * np.pi * 1000 * _seconds(20)),
    "a 440 Hz tone": 0.3 * np.sin(2 * np.pi * 440 * _seconds(20)),
    "a drone swelling every 5 s": 0.2
    * sum(np.sin(2 * np.pi * f * _seconds(20)) for f in (110, 165, 220, 330))
    * (1 + 0.1 * np.sin(2 * np.pi * 0.2 * _seconds(20))),
    "a 5 Hz vibrato": 0.3
    * np.sin(2 * np.pi * 440 * _seconds(20) + 3 * np.sin(10 * np.pi * _seconds(20))),
}


@pytest.mark.parametrize("name", sorted(TONES))
def test_a_tone_or_a_drone_without_onsets_has_no_steady_beat(name: str) -> None:
    song = analyze_signal(TONES[name].astype(np.float32), AUDIO, progress=False)
    assert song.beat_confidence == 0.0  # the comb alone read 0.28-0.97 here
    assert song.beat_confidence < AUDIO.min_beat_confidence


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_music_with_onsets_clears_the_onset_level(seed: int) -> None:
    from cc_motiongen.data.synthetic import synth_music
    from cc_motiongen.data.tempo import onset_envelopes

    y, _ = synth_music(seed, 96.0 + 17 * seed, 20.0, AUDIO.sample_rate)
    assert onset_envelopes(y, AUDIO).full.mean() > 1.5 * AUDIO.min_onset_db
    assert track_beats(y, AUDIO).confidence >= AUDIO.min_beat_confidence


def test_every_real_song_clears_the_onset_level() -> None:
    from cc_motiongen.data.features import load_audio
    from cc_motiongen.data.tempo import onset_envelopes

    for path in sorted(shared_data("music").glob("*.ogg")):  # measured 0.54-0.70 dB
        y = load_audio(path, AUDIO)[: 30 * AUDIO.sample_rate]
        assert onset_envelopes(y, AUDIO).full.mean() > 1.5 * AUDIO.min_onset_db, path.name
