"""The set-up warm-up runs the whole front end on its click track and finds the tempo."""

from __future__ import annotations

from cc_motiongen.config import AudioConfig
from cc_motiongen.data.warmup import WARM_BPM, click_track, warm_kernels


def test_click_track_is_a_fixed_mono_signal_of_the_stated_length() -> None:
    audio = AudioConfig()
    y = click_track(audio, seconds=2.0)
    assert y.shape == (2 * audio.sample_rate,) and y.dtype.name == "float32"
    assert (click_track(audio, seconds=2.0) == y).all()  # fixed seed: the same kernels each time


def test_warm_up_finds_the_click_tracks_tempo() -> None:
    assert abs(warm_kernels() - WARM_BPM) < 0.02 * WARM_BPM
