"""Helpers of the history-context tests: a small corpus with sections and styles, a tiny context
model trained by the real trainer, and a synthetic song to generate and edit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf
import yaml

from cc_motiongen.data.synthetic import synth_music
from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.types import AudioFeatures, MotionDim
from tiny_model import TINY_UNET

MOTION_FPS = 30.0
AUDIO_FPS = 22050 / 512
TEMPO = 120.0
PHRASE_S = 1.2
SECTIONS = ("intro", "verse", "chorus", "verse")
TINY_CONTEXT = {
    "device": "cpu",
    "unet": {
        **TINY_UNET,
        "context_dim": 16,
        "context_heads": 2,
        "context_layers": 1,
        "context_history": 3,
        "history_context": True,
    },
    "diffusion": {"timesteps": 50, "prediction": "x0"},
    "data": {"target_frames": 32, "val_fraction": 0.0, "cache": "memory"},
    "sampling": {"steps": 3, "num_candidates": 2, "guidance_scale": 1.5},
    "training": {"batch_size": 4, "warmup_steps": 1, "lr": 1e-3, "seed": 3},
    "run": {"max_steps": 4, "checkpoint_every": 4, "log_every": 2, "val_every": 100,
            "sample_every": 100},
}  # fmt: skip


def phrase_motion(rng: np.random.Generator, frames: int, offset: float) -> np.ndarray:
    """``(F, 25)`` float32 motion, unique per phrase (``offset`` shifts every channel)."""
    t = np.arange(frames)[:, None] / MOTION_FPS
    freq = rng.uniform(0.3, 2.0, size=MotionDim.CHANNELS)
    motion = np.sin(2 * np.pi * freq * t + rng.uniform(0, 6, MotionDim.CHANNELS)) + offset
    quat = motion[:, MotionDim.QUATERNION] + np.array([3.0, 0, 0, 0])
    motion[:, MotionDim.QUATERNION] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    motion[:, MotionDim.PHASE] = (t[:, 0] * TEMPO / 60.0) % 1.0
    return motion.astype(np.float32)


def write_context_corpus(root: Path, tracks: int = 3, phrases: int = 4) -> Path:
    """``tracks`` tracks of ``phrases`` phrases (1.2 s), sections and a style each."""
    rng = np.random.default_rng(0)
    beats = np.arange(0.0, PHRASE_S, 60.0 / TEMPO)
    for k in range(tracks):
        records = []
        for j in range(phrases):
            stack = rng.normal(size=(round(PHRASE_S * AUDIO_FPS), 163)).astype(np.float32)
            stack[:, 160:163] = np.abs(stack[:, 160:163])
            records.append(PhraseRecord(
                phrase_id=f"p{j}", start_time=j * PHRASE_S, end_time=(j + 1) * PHRASE_S,
                num_bars=1, audio=AudioFeatures.from_stacked(stack, AUDIO_FPS),
                motion=phrase_motion(rng, round(PHRASE_S * MOTION_FPS), 10 * k + j),
                beat_times=beats, tempo=TEMPO, section=SECTIONS[j % len(SECTIONS)],
            ))  # fmt: skip
        write_track(root, f"track{k}", records, tempo=TEMPO, audio_fps=AUDIO_FPS,
                    motion_fps=MOTION_FPS, style=("every_beat", "double_time")[k % 2])  # fmt: skip
    return root


def write_yaml(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc))
    return path


def write_song(path: Path, seconds: float = 18.0, seed: int = 4) -> Path:
    """A synthetic song at 120 bpm (several 4-bar phrases) as a WAV file."""
    audio, _ = synth_music(seed, TEMPO, seconds, 22050)
    sf.write(path, audio.astype(np.float32), 22050)
    return path
