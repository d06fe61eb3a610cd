"""Training augmentations of prepared phrases, deterministic given an RNG.

* :func:`time_stretch`: resample motion and audio to ``F * s`` frames, then crop (s > 1) or
  hold the last frame (s < 1) back to ``F`` = ``data.target_frames``. Derivative channels of the
  latent are rescaled (velocity and angular velocity by ``1 / s``, acceleration by
  ``1 / s**2``) so the stretched motion still satisfies the latent contract; beat and bar times
  and the tempo move with the content.
* :func:`scale_energy`: the energy scaling the paper leaves as a placeholder, implemented: an
  amplitude gain ``g`` multiplies RMS, multiplies a power mel by ``g**2`` or adds ``20 log10 g``
  to a dB mel, and (``data.energy_mfcc0``) shifts MFCC 0 by ``20 log10(g) * sqrt(n_mels)``, which
  is what an orthonormal DCT of the shifted dB mel gives. Chroma, centroid and onset strength
  (differences of dB mel) are gain invariant and stay untouched. Columns are selected by
  :class:`AudioLayout`, built from the audio config, never from hard-coded indices.
* additive motion noise is applied by the dataset after normalisation (see dataset.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from cc_motiongen.config import AudioConfig, DataConfig
from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim


@dataclass(frozen=True)
class AudioLayout:
    """Column layout of the stacked audio matrix for a given audio config."""

    mel: slice
    chroma: slice
    mfcc: slice
    rms: int
    centroid: int
    onset: int
    width: int

    @classmethod
    def from_config(cls, audio: AudioConfig) -> AudioLayout:
        mel_end = audio.n_mels
        chroma_end = mel_end + audio.n_chroma
        mfcc_end = chroma_end + audio.n_mfcc
        return cls(
            mel=slice(0, mel_end),
            chroma=slice(mel_end, chroma_end),
            mfcc=slice(chroma_end, mfcc_end),
            rms=mfcc_end,
            centroid=mfcc_end + 1,
            onset=mfcc_end + 2,
            width=audio.feature_dim,
        )

    @property
    def n_mels(self) -> int:
        return self.mel.stop - self.mel.start


@dataclass(frozen=True)
class PreparedPhrase:
    """A phrase at the dataset's frame grid, time-major float32, physical units."""

    motion: np.ndarray  # (F, 25)
    audio: np.ndarray  # (F, D)
    tempo: float | None
    beat_times: np.ndarray  # (K,) seconds from the phrase start
    bar_times: np.ndarray  # (M,) seconds from the phrase start
    fps: float  # frames per second of the grid: F / duration
    duration: float


def resample_at(
    x: np.ndarray, fps: float, times: np.ndarray, kind: Literal["linear", "cubic"] = "linear"
) -> np.ndarray:
    """Sample ``(T, C)`` recorded at ``fps`` at ``times`` (seconds) by SciPy linear interpolation.

    Both streams are sampled on the same clock, so audio and motion stay in sync whatever their
    native rates; times past the last frame hold the last value.
    """
    if x.ndim != 2 or x.shape[0] < 2:
        raise ShapeError("resampling needs (T >= 2, C)", expected="(T >= 2, C)", found=x.shape)
    from scipy.interpolate import interp1d  # 0.4 s of imports (SciPy's optimize with it)

    src = np.arange(x.shape[0]) / fps
    f = interp1d(
        src,
        x,
        axis=0,
        kind=kind if x.shape[0] >= 4 else "linear",
        bounds_error=False,
        fill_value=(x[0], x[-1]),
        assume_sorted=True,
        copy=False,
    )
    return np.asarray(f(times), dtype=np.float32)


def resample_motion(motion: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """:func:`resample_at` for ``(T, 25)`` latents that keeps their semantics.

    Linear interpolation across a phase wrap (0.97 -> 0.02) would invent a backward step to
    about 0.5, and between two unit quaternions it shortens them; so phase is unwrapped before
    and wrapped into [0, 1) after, and quaternions are renormalised. Motion is interpolated with
    a cubic spline (audio stays linear): a piecewise-linear position has kinks whose third
    derivative fails the jerk check and whose velocity no longer matches the central difference.
    """
    src = motion.astype(np.float64, copy=True)
    src[:, MotionDim.PHASE] = np.unwrap(src[:, MotionDim.PHASE], period=1.0)
    out = resample_at(src, fps, times, kind="cubic").astype(np.float64)
    out[:, MotionDim.PHASE] = np.mod(out[:, MotionDim.PHASE], 1.0)
    quat = out[:, MotionDim.QUATERNION]
    norm = np.linalg.norm(quat, axis=1, keepdims=True)
    out[:, MotionDim.QUATERNION] = quat / np.maximum(norm, 1e-8)
    return out.astype(np.float32)


def _shift_times(times: np.ndarray, factor: float, offset_s: float, duration: float) -> np.ndarray:
    moved = times * factor - offset_s
    return moved[(moved >= 0.0) & (moved < duration)]


def time_stretch(phrase: PreparedPhrase, factor: float, crop_start: float) -> PreparedPhrase:
    """Stretch content in time by ``factor`` (> 1: slower) and return the same number of frames.

    The stretched phrase lasts ``factor * F`` frames; ``crop_start`` in [0, 1] places the ``F``
    frame window inside it when it is longer, and a shorter one holds its last frame. Both
    resamplings (to the stretched length, back to ``F``) are done as one interpolation.
    """
    frames = phrase.motion.shape[0]
    offset = crop_start * max(0.0, frames * factor - frames)  # in output frames
    times = (np.arange(frames) + offset) / (phrase.fps * factor)  # source times, seconds
    motion = resample_motion(phrase.motion, phrase.fps, times)
    audio = resample_at(phrase.audio, phrase.fps, times)
    motion[:, MotionDim.VELOCITY] /= factor
    motion[:, MotionDim.ANGULAR_VELOCITY] /= factor
    motion[:, MotionDim.ACCELERATION] /= factor**2
    offset_s = offset / phrase.fps
    return replace(
        phrase,
        motion=motion,
        audio=audio,
        tempo=None if phrase.tempo is None else phrase.tempo / factor,
        beat_times=_shift_times(phrase.beat_times, factor, offset_s, phrase.duration),
        bar_times=_shift_times(phrase.bar_times, factor, offset_s, phrase.duration),
    )


def scale_energy(
    audio: np.ndarray, gain: float, layout: AudioLayout, mel_scale: str, mfcc0: bool
) -> np.ndarray:
    """Apply an amplitude ``gain`` to the energy-related columns of stacked ``(F, D)`` audio."""
    if audio.ndim != 2 or audio.shape[1] < layout.onset + 1:
        raise ShapeError(
            "audio must be stacked (F, D)", expected=f"(F, {layout.width})", found=audio.shape
        )
    if not gain > 0:
        raise ValueError(f"energy gain must be positive, found {gain}")
    out = audio.copy()
    db = 20.0 * math.log10(gain)
    out[:, layout.rms] *= gain
    if mel_scale == "db":
        out[:, layout.mel] += db
    elif mel_scale == "power":
        out[:, layout.mel] *= gain**2
    else:
        raise ValueError(f"data.mel_scale must be 'db' or 'power', found {mel_scale!r}")
    if mfcc0:
        out[:, layout.mfcc.start] += db * math.sqrt(layout.n_mels)
    return out


def augment(
    phrase: PreparedPhrase, data: DataConfig, layout: AudioLayout, rng: np.random.Generator
) -> PreparedPhrase:
    """Time stretch then energy scaling, each drawn from ``rng`` when enabled in ``data``."""
    if data.time_stretch > 0:
        factor = 1.0 + rng.uniform(-data.time_stretch, data.time_stretch)
        phrase = time_stretch(phrase, factor, float(rng.uniform()))
    if data.energy_scale > 0:
        gain = 1.0 + rng.uniform(-data.energy_scale, data.energy_scale)
        audio = scale_energy(phrase.audio, gain, layout, data.mel_scale, data.energy_mfcc0)
        phrase = replace(phrase, audio=audio)
    return phrase
