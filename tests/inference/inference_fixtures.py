"""Valid motion latents and a matching condition, built by the latent contract (contract.py).

Independent of the other test folders on purpose: these tests pin the inference layer only.
The motion dances to a 120 bpm piece: speed follows the audio energy and dips on the beats,
momentum (kinetic energy) dips on the beats, tension follows the spectral centroid, phase is
the beat phase.
"""

from __future__ import annotations

import numpy as np

from cc_motiongen.config import SanityConfig
from cc_motiongen.contract import angular_velocity, curvature, time_derivative
from cc_motiongen.types import AudioCondition, AudioFeatures, MotionDim

AUDIO_FPS = 22050 / 512
FPS = 30.0
TEMPO = 120.0
PERIOD = 60.0 / TEMPO
# Thresholds pinned for these tests (the defaults are recalibrated on data elsewhere): the tests
# pin the inference logic, and the failing candidates below are built against these numbers.
SANITY = SanityConfig(
    max_abs=50.0, jerk_max=5000.0, jerk_percentile=1500.0, quat_norm_tol=0.05,
    quat_max_angle_deg=45.0, phase_tol=0.05, phase_backward_tol=0.02, phase_rate_tol=0.25,
    velocity_rel_tol=0.1, acceleration_rel_tol=0.2,
)  # fmt: skip


def energy(t: np.ndarray) -> np.ndarray:
    return 0.6 + 0.4 * np.sin(2 * np.pi * 0.2 * t)


def _quaternions(angle: np.ndarray, axis: np.ndarray) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis], 1)


def good_motion(frames: int = 120, seed: int = 0) -> np.ndarray:
    """A valid ``(F, 25)`` float32 latent that passes every default sanity check."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / FPS
    dip = 0.55 + 0.45 * np.sin(np.pi * t / PERIOD) ** 2  # kinematic beats on the beats
    speed = 0.8 * energy(t) * dip
    heading = rng.uniform(0, 2 * np.pi) + 0.6 * np.sin(2 * np.pi * 0.13 * t)
    direction = np.stack([np.cos(heading), 0.2 * np.sin(2 * np.pi * 0.2 * t), np.sin(heading)], 1)
    m = np.zeros((frames, MotionDim.CHANNELS))
    m[:, MotionDim.POSITION] = np.cumsum(speed[:, None] * direction, axis=0) / FPS
    m[:, MotionDim.VELOCITY] = time_derivative(m[:, MotionDim.POSITION], FPS)
    m[:, MotionDim.ACCELERATION] = time_derivative(m[:, MotionDim.VELOCITY], FPS)
    m[:, MotionDim.QUATERNION] = _quaternions(0.4 * t + rng.uniform(0, 1), rng.normal(size=3))
    m[:, MotionDim.ANGULAR_VELOCITY] = angular_velocity(m[:, MotionDim.QUATERNION], FPS)
    m[:, MotionDim.CURVATURE] = curvature(m[:, MotionDim.VELOCITY], m[:, MotionDim.ACCELERATION])
    m[:, MotionDim.TENSION] = 0.5 + 0.4 * np.sin(2 * np.pi * 0.1 * t)
    beat_phase = np.mod(t / PERIOD, 1.0)
    bumps = np.exp(-0.5 * (np.minimum(beat_phase, 1 - beat_phase) * PERIOD / 0.06) ** 2)
    m[:, MotionDim.MOMENTUM] = 0.2 + 0.8 * energy(t) * (1.4 - bumps)  # dips on the beats
    m[:, MotionDim.STABILITY] = 0.8
    m[:, MotionDim.PHASE] = beat_phase
    return m.astype(np.float32)


def condition(duration: float = 4.0, seed: int = 0) -> AudioCondition:
    """The matching condition: 163 features at 22050/512 fps, beats every 0.5 s, bars every 2."""
    rng = np.random.default_rng(seed + 1000)
    frames = int(np.ceil(duration * AUDIO_FPS))
    t = np.arange(frames) / AUDIO_FPS
    beats = np.arange(0.0, duration - 1e-9, PERIOD)
    near = np.min(np.abs(t[:, None] - beats[None]), axis=1)
    hit = np.exp(-0.5 * (near / 0.03) ** 2)
    rms = 0.05 + 0.1 * energy(t) * (0.5 + 0.5 * hit)
    features = AudioFeatures(
        mel=-50 + 20 * np.log10(rms)[:, None] + rng.normal(0, 2.0, (frames, 128)),
        chroma=rng.uniform(0, 1, (frames, 12)),
        mfcc=rng.normal(0, 10, (frames, 20)),
        rms=rms,
        spectral_centroid=2000 + 800 * np.sin(2 * np.pi * 0.1 * t),
        onset_strength=0.2 + 3.0 * hit + rng.uniform(0, 0.1, frames),
        fps=AUDIO_FPS,
    )
    return AudioCondition(
        features=features.stack(),
        fps=AUDIO_FPS,
        tempo=TEMPO,
        beat_times=beats,
        bar_times=beats[::4],
    )
