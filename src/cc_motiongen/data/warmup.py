"""Compile librosa's numba kernels once, in one process: ``python -m cc_motiongen.data.warmup``.

librosa compiles its beat-tracking, peak-picking, tuning and zero-crossing kernels with numba on
first use and caches them beside its sources. Two processes compiling the same kernel at once can
leave that cache corrupt, and every later process that loads it dies with a segmentation fault
(seen here: two test workers featurizing on a fresh install). ``scripts/setup.sh`` therefore runs
the audio front end once, before anything runs in parallel, on a few seconds of synthetic clicks
with every optional feature on, so that each kernel our features use is compiled and cached by
one process (a cost the first featurization would pay anyway).
"""

from __future__ import annotations

import numpy as np

from cc_motiongen.config import AudioConfig
from cc_motiongen.data.features import analyze_signal

WARM_SECONDS = 6.0
WARM_BPM = 120.0
CLICK_S = 0.02


def click_track(audio: AudioConfig, seconds: float = WARM_SECONDS) -> np.ndarray:
    """A mono click every beat at :data:`WARM_BPM` over faint noise, float32, fixed seed."""
    rate = audio.sample_rate
    rng = np.random.default_rng(0)
    y = 0.01 * rng.standard_normal(int(seconds * rate))
    click = np.hanning(int(CLICK_S * rate)) * np.sin(
        2 * np.pi * 1000.0 * np.arange(int(CLICK_S * rate)) / rate
    )
    for start in np.arange(0.0, seconds - CLICK_S, 60.0 / WARM_BPM):
        i = int(start * rate)
        y[i : i + click.size] += click
    return y.astype(np.float32)


def warm_kernels() -> float:
    """Analyse a click track with every optional feature on; returns the tempo found."""
    audio = AudioConfig(include_zcr=True, feature_dim=AudioConfig().feature_dim + 1)
    return analyze_signal(click_track(audio), audio, progress=False).tempo


if __name__ == "__main__":
    print(f"numba kernels compiled (click track at {warm_kernels():.1f} bpm)")
