"""Core types: audio features, phrases, motion, the condition, results (docs/data.md).

Arrays here are time-major ``(T, C)``. The model works channel-first ``(B, C, T)``; the data
layer and the sampler convert, nowhere else.

The motion latent's channels follow :class:`MotionDim` (position, velocity, acceleration,
quaternion (w, x, y, z), angular velocity, tension, momentum, curvature, stability, phase,
reserved); what ties them (derivatives, jerk, sign continuity, curvature, phase, ranges) is the
latent contract, :mod:`cc_motiongen.contract`. Times (beats, bars) are seconds from the phrase
start.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from cc_motiongen.errors import DataError, ShapeError


class MotionDim:
    """Channel table of the 25-channel motion latent: the one place its semantics live."""

    POSITION: ClassVar[slice] = slice(0, 3)
    VELOCITY: ClassVar[slice] = slice(3, 6)
    ACCELERATION: ClassVar[slice] = slice(6, 9)
    QUATERNION: ClassVar[slice] = slice(9, 13)
    ANGULAR_VELOCITY: ClassVar[slice] = slice(13, 16)
    TENSION: ClassVar[int] = 16
    MOMENTUM: ClassVar[int] = 17
    CURVATURE: ClassVar[slice] = slice(18, 21)
    STABILITY: ClassVar[int] = 21
    PHASE: ClassVar[int] = 22
    RESERVED: ClassVar[slice] = slice(23, 25)
    CHANNELS: ClassVar[int] = 25
    STYLE: ClassVar[tuple[int, ...]] = (16, 17, 21)  # tension, momentum, stability: the manner

    GROUPS: ClassVar[dict[str, slice]] = {
        "position": POSITION,
        "velocity": VELOCITY,
        "acceleration": ACCELERATION,
        "quaternion": QUATERNION,
        "angular_velocity": ANGULAR_VELOCITY,
        "tension": slice(16, 17),
        "momentum": slice(17, 18),
        "curvature": CURVATURE,
        "stability": slice(21, 22),
        "phase": slice(22, 23),
        "reserved": RESERVED,
    }


def resample_time(x: np.ndarray, frames: int) -> np.ndarray:
    """Linear interpolation of ``(T, C)`` (or ``(T,)``) to ``frames`` samples, ends aligned."""
    if frames <= 0:
        raise ShapeError("frames must be positive", expected="> 0", found=frames)
    src = x.shape[0]
    if src == frames:
        return x.copy()
    if src == 1:
        return np.repeat(x, frames, axis=0)
    pos = np.linspace(0.0, src - 1.0, frames)
    lo = np.clip(np.floor(pos).astype(np.int64), 0, src - 2)
    w = (pos - lo).astype(x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64)
    if x.ndim > 1:
        w = w.reshape((-1,) + (1,) * (x.ndim - 1))
    return x[lo] * (1 - w) + x[lo + 1] * w


AUDIO_FIELDS: tuple[str, ...] = (
    "mel",
    "chroma",
    "mfcc",
    "rms",
    "spectral_centroid",
    "onset_strength",
)
FLOAT_DTYPES = (np.float16, np.float32, np.float64)


class TimeSpan:
    """A mixin of records with ``start_time`` and ``end_time`` (seconds): their duration."""

    start_time: float
    end_time: float

    @property
    def duration(self) -> float:
        return self.end_time - self.start_time


class FramesAtRate:
    """A mixin of records with ``frames`` at ``fps``: their duration in seconds."""

    fps: float

    @property
    def frames(self) -> int:
        raise NotImplementedError

    @property
    def duration(self) -> float:
        return self.frames / self.fps


@dataclass(frozen=True)
class AudioFeatures:
    """Per-frame audio features; ``stack()`` gives the ``(T, 163)`` condition."""

    mel: np.ndarray  # (T, 128) log power
    chroma: np.ndarray  # (T, 12)
    mfcc: np.ndarray  # (T, 20)
    rms: np.ndarray  # (T,)
    spectral_centroid: np.ndarray  # (T,)
    onset_strength: np.ndarray  # (T,)
    fps: float
    zcr: np.ndarray | None = None  # (T,)

    CHANNELS: ClassVar[int] = 163  # width of the stacked condition without zcr
    # Column layout of the stacked matrix; scalar series follow the three bands.
    RMS: ClassVar[int] = 160
    CENTROID: ClassVar[int] = 161
    ONSET: ClassVar[int] = 162
    ZCR: ClassVar[int] = 163
    MEL: ClassVar[slice] = slice(0, 128)
    CHROMA: ClassVar[slice] = slice(128, 140)
    MFCC: ClassVar[slice] = slice(140, 160)

    @property
    def frames(self) -> int:
        return int(self.rms.shape[0])

    def _named(self) -> list[tuple[str, np.ndarray]]:
        items = [(name, getattr(self, name)) for name in AUDIO_FIELDS]
        if self.zcr is not None:
            items.append(("zcr", self.zcr))
        return items

    def stack(self) -> np.ndarray:
        """Time-major float32 ``(T, 163)``, or ``(T, 164)`` with zcr; validates every field."""
        frames = None
        columns = []
        for name, arr in self._named():
            arr = np.asarray(arr)
            if arr.dtype.type not in FLOAT_DTYPES:
                raise DataError(
                    "audio feature has a non-float dtype",
                    key=name,
                    expected="float16/32/64",
                    found=arr.dtype,
                )
            if arr.ndim == 1:
                arr = arr[:, None]
            if arr.ndim != 2:
                raise DataError("audio feature must be (T,) or (T, C)", key=name, found=arr.shape)
            if frames is None:
                frames = arr.shape[0]
            if arr.shape[0] != frames:
                raise DataError(
                    "audio features have different lengths",
                    key=name,
                    expected=frames,
                    found=arr.shape[0],
                )
            if not np.isfinite(arr).all():
                raise DataError("audio feature has non-finite values", key=name)
            columns.append(arr.astype(np.float32, copy=False))
        return np.concatenate(columns, axis=1)

    @classmethod
    def from_stacked(cls, stacked: np.ndarray, fps: float) -> AudioFeatures:
        """Split a stacked ``(T, 163|164)`` matrix back into named features."""
        if stacked.ndim != 2 or stacked.shape[1] not in (163, 164):
            raise ShapeError("stacked audio must be (T, 163) or (T, 164)", found=stacked.shape)
        return cls(
            mel=stacked[:, cls.MEL],
            chroma=stacked[:, cls.CHROMA],
            mfcc=stacked[:, cls.MFCC],
            rms=stacked[:, cls.RMS],
            spectral_centroid=stacked[:, cls.CENTROID],
            onset_strength=stacked[:, cls.ONSET],
            zcr=stacked[:, cls.ZCR] if stacked.shape[1] == 164 else None,
            fps=fps,
        )


class TrainingSample(NamedTuple):
    """Motion ``(F, 25)`` and audio ``(F, D)``, time-major float32 at the motion frame count."""

    motion: np.ndarray
    audio: np.ndarray


@dataclass(frozen=True)
class PhraseData:
    """One phrase of a track: audio features, optional motion latents and musical timing."""

    track_id: str
    phrase_id: str
    audio: AudioFeatures
    motion: np.ndarray | None  # (F, 25) or None for an inference-only phrase
    tempo: float | None
    beat_times: np.ndarray  # (K,) seconds from the phrase start
    bar_times: np.ndarray  # (K // 4,) seconds from the phrase start
    duration: float
    motion_fps: float = 30.0
    key: str | None = None
    mode: str | None = None
    style: str | None = None
    section: str | None = None

    def to_training_sample(self) -> TrainingSample:
        """Motion and audio at the motion frame count (audio resampled with NumPy)."""
        if self.motion is None:
            raise DataError(
                "phrase has no motion; it is an inference condition only",
                key=f"{self.track_id}/{self.phrase_id}",
            )
        audio = self.audio.stack()
        frames = self.motion.shape[0]
        return TrainingSample(
            self.motion.astype(np.float32, copy=False), resample_time(audio, frames)
        )

    def to_condition(self) -> AudioCondition:
        return AudioCondition(
            features=self.audio.stack(),
            fps=self.audio.fps,
            tempo=self.tempo,
            beat_times=self.beat_times,
            bar_times=self.bar_times,
            key=self.key,
            mode=self.mode,
        )


@dataclass(frozen=True)
class MotionTrajectory(FramesAtRate):
    """A motion latent sequence ``(F, 25)`` at ``fps`` with accessors per MotionDim group."""

    data: np.ndarray
    fps: float

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.shape[1] != MotionDim.CHANNELS:
            raise ShapeError(
                "motion must be (F, 25)",
                expected=f"(F, {MotionDim.CHANNELS})",
                found=self.data.shape,
            )

    @property
    def frames(self) -> int:
        return int(self.data.shape[0])

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.frames) / self.fps

    def group(self, name: str) -> np.ndarray:
        return self.data[:, MotionDim.GROUPS[name]]

    @property
    def position(self) -> np.ndarray:
        return self.data[:, MotionDim.POSITION]

    @property
    def velocity(self) -> np.ndarray:
        return self.data[:, MotionDim.VELOCITY]

    @property
    def acceleration(self) -> np.ndarray:
        return self.data[:, MotionDim.ACCELERATION]

    @property
    def quaternion(self) -> np.ndarray:
        return self.data[:, MotionDim.QUATERNION]

    @property
    def angular_velocity(self) -> np.ndarray:
        return self.data[:, MotionDim.ANGULAR_VELOCITY]

    @property
    def tension(self) -> np.ndarray:
        return self.data[:, MotionDim.TENSION]

    @property
    def momentum(self) -> np.ndarray:
        return self.data[:, MotionDim.MOMENTUM]

    @property
    def phase(self) -> np.ndarray:
        return self.data[:, MotionDim.PHASE]

    @property
    def speed(self) -> np.ndarray:
        return np.linalg.norm(self.velocity, axis=1)


@dataclass(frozen=True)
class AudioCondition:
    """What inference is conditioned on: stacked features plus musical timing."""

    features: np.ndarray  # (T, D) time-major, stacked AudioFeatures
    fps: float  # audio feature frame rate
    tempo: float | None
    beat_times: np.ndarray  # (K,) seconds
    bar_times: np.ndarray  # (M,) seconds
    key: str | None = None
    mode: str | None = None
    context: np.ndarray | None = None  # (E,) optional context embedding

    @property
    def duration(self) -> float:
        return self.features.shape[0] / self.fps

    def named(self) -> AudioFeatures:
        return AudioFeatures.from_stacked(self.features, self.fps)


# ---------------------------------------------------------------- results: small typed records
# The checks' and the scorer's results; a generation's record is in cc_motiongen/results.py.


@dataclass(frozen=True)
class CheckResult:
    """One sanity sub-check; ``passed`` is None when the check was skipped."""

    name: str
    passed: bool | None
    value: float | None
    threshold: float | None


@dataclass(frozen=True)
class SanityReport:
    passed: bool
    checks: tuple[CheckResult, ...]

    @property
    def failed(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.checks if c.passed is False)

    def summary(self) -> str:
        if self.passed:
            return "all checks passed"
        bad = [c for c in self.checks if c.passed is False]
        return "; ".join(f"{c.name}: {c.value:.4g} > {c.threshold:.4g}" for c in bad)


@dataclass(frozen=True)
class MusicalityScore:
    total: float
    confidence: float
    components: dict[str, float]
    energy_lag_s: float = 0.0
    tension_lag_s: float = 0.0


@dataclass(frozen=True)
class BeatAlignment:
    """The literature's Beat Alignment Score in both directions, with sigma and fps stated."""

    music_to_motion: float
    motion_to_music: float
    sigma_s: float
    fps: float


@dataclass(frozen=True)
class Candidate:
    index: int
    seed: int
    motion: np.ndarray  # (F, 25) physical units
    sanity: SanityReport
    score: MusicalityScore | None
    beat_alignment: BeatAlignment | None = None
