"""Helpers of the training tests: a tiny on-disk corpus that keeps the latent contract, and
tiny settings for fast training."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cc_motiongen.contract import time_derivative
from cc_motiongen.data.writer import PhraseRecord, write_track
from cc_motiongen.types import AudioFeatures, MotionDim

MOTION_FPS = 30.0
AUDIO_FPS = 22050 / 512
TEMPO = 120.0
PHRASE_S = 1.2

TINY: dict[str, Any] = {
    "device": "cpu",
    "unet": {
        "base_channels": 8,
        "channel_mults": [1, 2],
        "attention_levels": [1],
        "attention_heads": 2,
        "norm_groups": 4,
        "time_embed_dim": 16,
        "dropout": 0.1,  # makes the global torch RNG matter for exact resume
    },
    "diffusion": {"timesteps": 50},
    "data": {"target_frames": 16, "val_fraction": 0.25},
    "sampling": {"steps": 4, "guidance_scale": 1.5},
    "training": {
        "batch_size": 2,
        "warmup_steps": 3,
        "lr": 1e-3,
        "cond_dropout": 0.3,
        "seed": 11,
    },
    "run": {
        "max_steps": 12,
        "checkpoint_every": 3,
        "keep_last": 3,
        "log_every": 1,
        "val_every": 4,
        "sample_every": 6,
    },
}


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


def write_corpus(root: Path, tracks: int = 4, phrases: int = 3, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    beats = np.arange(0.0, PHRASE_S, 60.0 / TEMPO)
    for k in range(tracks):
        records = [
            PhraseRecord(
                phrase_id=f"p{j}",
                start_time=j * PHRASE_S,
                end_time=(j + 1) * PHRASE_S,
                num_bars=1,
                audio=_audio(rng, round(PHRASE_S * AUDIO_FPS)),
                motion=contract_motion(rng, round(PHRASE_S * MOTION_FPS)),
                beat_times=beats,
                tempo=TEMPO,
            )
            for j in range(phrases)
        ]
        write_track(
            root, f"track{k}", records, tempo=TEMPO, audio_fps=AUDIO_FPS, motion_fps=MOTION_FPS
        )
    return root


def deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and key in out else value
    return out


def write_config(path: Path, **sections: Any) -> Path:
    path.write_text(yaml.safe_dump(deep_merge(TINY, sections)))
    return path
