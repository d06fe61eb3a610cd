"""Valid motion latents and matching music, built by the latent contract (``types.py``).

The motion obeys the contract exactly: smooth position, velocity = time_derivative(position),
acceleration = time_derivative(velocity), a unit quaternion integrated from a smooth angular
velocity, phase = beat phase (one cycle per beat). It is coupled to the music the way a dancer
would be: speed follows the audio energy and dips on every beat (kinematic beats), momentum
(kinetic energy) dips on the beats with it, tension follows the spectral centroid, and the
motion slows over its last beat before ending on a bar line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cc_motiongen.contract import time_derivative
from cc_motiongen.types import AudioCondition, AudioFeatures, MotionDim

AUDIO_FPS = 22050 / 512


@dataclass(frozen=True)
class Song:
    """A made-up piece: tempo, first beat, and its slow energy and brightness curves."""

    tempo: float = 120.0
    beat0: float = 0.0
    energy_freq: float = 0.11  # Hz of the loudness swell
    energy_phase: float = 0.0
    arc_freq: float = 0.07  # Hz of the brightness arc
    arc_phase: float = 0.0

    @property
    def period(self) -> float:
        return 60.0 / self.tempo

    def beats(self, duration: float) -> np.ndarray:
        return np.arange(self.beat0, duration + 1e-9, self.period)

    def energy(self, t: np.ndarray) -> np.ndarray:
        return 0.6 + 0.4 * np.sin(2 * np.pi * self.energy_freq * t + self.energy_phase)

    def arc(self, t: np.ndarray) -> np.ndarray:
        return np.sin(2 * np.pi * self.arc_freq * t + self.arc_phase)

    def beat_phase(self, t: np.ndarray) -> np.ndarray:
        return np.mod((t - self.beat0) / self.period, 1.0)


def _quaternions(omega: np.ndarray, fps: float) -> np.ndarray:
    """Integrate body angular velocity (F, 3) rad/s into unit quaternions (w, x, y, z)."""
    q = np.empty((omega.shape[0], 4))
    q[0] = (np.cos(0.3), np.sin(0.3), 0.0, 0.0)
    for i in range(1, omega.shape[0]):
        w = omega[i - 1] / fps
        angle = np.linalg.norm(w)
        axis = w / angle if angle > 0 else np.zeros(3)
        dq = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
        a, b = q[i - 1], dq
        q[i] = (
            a[0] * b[0] - a[1:] @ b[1:],
            *(a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])),
        )
        q[i] /= np.linalg.norm(q[i])
    return q


def build_motion(
    song: Song | None = None, frames: int = 240, fps: float = 30.0, seed: int = 0
) -> np.ndarray:
    """A valid (F, 25) float64 latent dancing to ``song``."""
    song = song or Song()
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    duration = frames / fps
    dip = 0.55 + 0.45 * np.sin(np.pi * (t - song.beat0) / song.period) ** 2  # minima on beats
    landing = np.clip((duration - t) / song.period, 0.15, 1.0)  # slows over the last beat
    speed = 0.8 * song.energy(t) * dip * landing
    heading = rng.uniform(0, 2 * np.pi) + 0.6 * np.sin(2 * np.pi * 0.13 * t)
    direction = np.stack([np.cos(heading), np.sin(heading), 0.2 * np.sin(2 * np.pi * 0.2 * t)], 1)
    position = np.cumsum(speed[:, None] * direction, axis=0) / fps + rng.normal(0, 1, 3)
    m = np.zeros((frames, MotionDim.CHANNELS))
    m[:, MotionDim.POSITION] = position
    m[:, MotionDim.VELOCITY] = time_derivative(position, fps)
    m[:, MotionDim.ACCELERATION] = time_derivative(m[:, MotionDim.VELOCITY], fps)
    freqs = rng.uniform(0.1, 0.4, 3)
    omega = 1.2 * np.sin(2 * np.pi * freqs[None] * t[:, None] + rng.uniform(0, 6, 3))
    m[:, MotionDim.ANGULAR_VELOCITY] = omega
    m[:, MotionDim.QUATERNION] = _quaternions(omega, fps)
    m[:, MotionDim.TENSION] = 0.5 + 0.4 * song.arc(t)
    bumps = np.exp(-0.5 * ((song.beat_phase(t + song.period / 2) - 0.5) * song.period / 0.06) ** 2)
    m[:, MotionDim.MOMENTUM] = 0.2 + 0.8 * song.energy(t) * (1.4 - bumps)  # dips on beats
    m[:, MotionDim.CURVATURE] = 0.3 * np.sin(2 * np.pi * 0.25 * t[:, None] + np.arange(3))
    m[:, MotionDim.STABILITY] = 0.8 + 0.1 * np.cos(2 * np.pi * 0.1 * t)
    m[:, MotionDim.PHASE] = song.beat_phase(t)
    return m


def build_features(song: Song | None = None, duration: float = 8.0, seed: int = 0):
    """Audio features of ``song`` at 22050/512 fps: loud and onset-rich on the beats."""
    song = song or Song()
    rng = np.random.default_rng(seed + 1000)
    frames = int(np.ceil(duration * AUDIO_FPS)) + 1
    t = np.arange(frames) / AUDIO_FPS
    near = np.min(np.abs(t[:, None] - song.beats(duration)[None]), axis=1)
    hit = np.exp(-0.5 * (near / 0.03) ** 2)
    rms = 0.05 + 0.1 * song.energy(t) * (0.5 + 0.5 * hit)
    return AudioFeatures(
        mel=-50 + 20 * np.log10(rms)[:, None] + rng.normal(0, 2.0, (frames, 128)),
        chroma=rng.uniform(0, 1, (frames, 12)),
        mfcc=rng.normal(0, 10, (frames, 20)),
        rms=rms,
        spectral_centroid=2000 + 800 * song.arc(t),
        onset_strength=0.2 + 3.0 * hit + rng.uniform(0, 0.1, frames),
        fps=AUDIO_FPS,
    )


def build_condition(
    song: Song | None = None, duration: float = 8.0, seed: int = 0
) -> AudioCondition:
    """The AudioCondition of ``song``: its features with beats and bars (every fourth beat)."""
    song = song or Song()
    beats = song.beats(duration)
    return AudioCondition(
        features=build_features(song, duration, seed).stack(),
        fps=AUDIO_FPS,
        tempo=song.tempo,
        beat_times=beats,
        bar_times=beats[::4],
    )
