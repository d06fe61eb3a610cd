"""The one writer of small corpora for the tests: tracks in the on-disk format (docs/data.md)
written through data/writer.py, with music features and motion that keeps the latent contract
exactly (velocity and acceleration are the position's time derivatives, unit quaternions, the
beat phase at 120 bpm). Loader tests that need files the writer refuses to write (broken ones)
write them by hand (``data/phrase_files.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cc_motiongen.contract import time_derivative
from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.types import AudioFeatures, MotionDim

MOTION_FPS = 30.0
AUDIO_FPS = 22050 / 512
TEMPO = 120.0
PHRASE_S = 1.2


def smooth(rng: np.random.Generator, frames: int, channels: int, fps: float) -> np.ndarray:
    """Sum of a few random sinusoids per channel: (frames, channels) float64."""
    t = np.arange(frames)[:, None] / fps
    out = np.zeros((frames, channels))
    for _ in range(3):
        freq = rng.uniform(0.2, 2.0, size=channels)
        phase = rng.uniform(0, 2 * np.pi, size=channels)
        out += rng.uniform(0.2, 1.0, size=channels) * np.sin(2 * np.pi * freq * t + phase)
    return out


def contract_motion(rng: np.random.Generator, frames: int, fps: float = MOTION_FPS) -> np.ndarray:
    """(F, 25) float32 motion that satisfies the latent contract exactly (in float64)."""
    motion = smooth(rng, frames, MotionDim.CHANNELS, fps)
    position = motion[:, MotionDim.POSITION]
    velocity = time_derivative(position, fps)
    motion[:, MotionDim.VELOCITY] = velocity
    motion[:, MotionDim.ACCELERATION] = time_derivative(velocity, fps)
    quat = motion[:, MotionDim.QUATERNION] + np.array([2.0, 0, 0, 0])
    motion[:, MotionDim.QUATERNION] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    motion[:, MotionDim.PHASE] = (np.arange(frames) / fps * TEMPO / 60.0) % 1.0
    motion[:, MotionDim.RESERVED] = 0.0
    return motion.astype(np.float32)


def _audio(rng: np.random.Generator, frames: int) -> AudioFeatures:
    stack = smooth(rng, frames, 163, AUDIO_FPS).astype(np.float32)
    stack[:, 160:163] = np.abs(stack[:, 160:163])
    return AudioFeatures.from_stacked(stack, AUDIO_FPS)


def write_corpus(
    root: Path, tracks: int = 4, phrases: int = 3, *, seconds: float = PHRASE_S, seed: int = 0
) -> Path:
    """``tracks`` tracks ``track00``.. of ``phrases`` phrases ``p000``.. of ``seconds`` each, at
    120 bpm, with motion that keeps the latent contract; returns ``root``."""
    rng = np.random.default_rng(seed)
    beats = np.arange(0.0, seconds, 60.0 / TEMPO)
    for k in range(tracks):
        records = [
            PhraseRecord(
                phrase_id=f"p{j:03d}",
                start_time=j * seconds,
                end_time=(j + 1) * seconds,
                num_bars=1,
                audio=_audio(rng, round(seconds * AUDIO_FPS)),
                motion=contract_motion(rng, round(seconds * MOTION_FPS)),
                beat_times=beats,
                tempo=TEMPO,
            )
            for j in range(phrases)
        ]
        write_track(
            root, f"track{k:02d}", records, tempo=TEMPO, audio_fps=AUDIO_FPS, motion_fps=MOTION_FPS
        )
    return root
