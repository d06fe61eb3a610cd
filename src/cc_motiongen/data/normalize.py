"""Per-channel normalisation statistics of motion and audio.

:meth:`Normalizer.compute` makes one streaming pass over the training split (Chan's parallel
update of count, mean and sum of squared deviations, in float64; no full copy of the data in
memory). A channel whose standard deviation is below ``data.norm_min_std`` keeps std 1, so
near-constant channels are centred but never divided by ~0. The statistics are saved as strict
JSON and applied identically by the training dataset and by inference.

Layouts: NumPy arrays are time-major ``(..., T, C)``; torch tensors are channel-first
``(B, C, T)`` or ``(C, T)``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from cc_motiongen.atomic import write_atomic
from cc_motiongen.config import DataConfig
from cc_motiongen.errors import DataError, ShapeError

FORMAT = "cc_motiongen.normalizer"
VERSION = 1
FIELDS = ("motion_mean", "motion_std", "audio_mean", "audio_std")
ArrayOrTensor = TypeVar("ArrayOrTensor")


class RunningMoments:
    """Streaming per-channel mean and variance (Chan et al. parallel update, float64)."""

    def __init__(self) -> None:
        self.count = 0
        self.mean: np.ndarray | None = None
        self.m2: np.ndarray | None = None

    def update(self, x: np.ndarray) -> None:
        """Add rows of ``(N, C)``."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] == 0:
            raise ShapeError("moments need (N > 0, C) rows", expected="(N, C)", found=x.shape)
        n, mean = x.shape[0], x.mean(axis=0)
        m2 = ((x - mean) ** 2).sum(axis=0)
        if self.mean is None or self.m2 is None:
            self.count, self.mean, self.m2 = n, mean, m2
            return
        if mean.shape != self.mean.shape:
            raise ShapeError(
                "channel count changed between updates", expected=self.mean.shape, found=mean.shape
            )
        total = self.count + n
        delta = mean - self.mean
        self.mean = self.mean + delta * (n / total)
        self.m2 = self.m2 + m2 + delta**2 * (self.count * n / total)
        self.count = total

    def result(self, min_std: float) -> tuple[np.ndarray, np.ndarray]:
        if self.mean is None or self.m2 is None:
            raise DataError("no samples to compute normalisation statistics from")
        std = np.sqrt(self.m2 / self.count)
        std = np.where(std < min_std, 1.0, std)
        return self.mean.astype(np.float32), std.astype(np.float32)


@dataclass(frozen=True, eq=False)
class Normalizer:
    """Per-channel ``(x - mean) / std`` for motion and audio; float32 arrays of shape ``(C,)``."""

    motion_mean: np.ndarray
    motion_std: np.ndarray
    audio_mean: np.ndarray
    audio_std: np.ndarray

    def __post_init__(self) -> None:
        for name in FIELDS:
            arr = np.asarray(getattr(self, name), dtype=np.float32)
            if arr.ndim != 1 or not np.isfinite(arr).all():
                raise DataError(
                    "normaliser statistics must be finite 1-D arrays", key=name, found=arr.shape
                )
            object.__setattr__(self, name, arr)
        for kind in ("motion", "audio"):
            mean, std = getattr(self, f"{kind}_mean"), getattr(self, f"{kind}_std")
            if mean.shape != std.shape or not (std > 0).all():
                raise DataError(
                    "std must be positive and match the mean",
                    key=f"{kind}_std",
                    expected=mean.shape,
                    found=std.shape,
                )

    # ------------------------------------------------------------------ apply

    def normalize_motion(self, x: ArrayOrTensor) -> ArrayOrTensor:
        return _apply(x, self.motion_mean, self.motion_std, inverse=False)

    def denormalize_motion(self, x: ArrayOrTensor) -> ArrayOrTensor:
        return _apply(x, self.motion_mean, self.motion_std, inverse=True)

    def normalize_audio(self, x: ArrayOrTensor) -> ArrayOrTensor:
        return _apply(x, self.audio_mean, self.audio_std, inverse=False)

    def denormalize_audio(self, x: ArrayOrTensor) -> ArrayOrTensor:
        return _apply(x, self.audio_mean, self.audio_std, inverse=True)

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"format": FORMAT, "version": VERSION}
        doc.update({name: getattr(self, name).tolist() for name in FIELDS})
        return doc

    @classmethod
    def from_dict(cls, doc: Any) -> Normalizer:
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise DataError(
                "not a normaliser document",
                key="format",
                expected=FORMAT,
                found=doc.get("format") if isinstance(doc, dict) else type(doc),
            )
        if doc.get("version") != VERSION:
            raise DataError(
                "unsupported normaliser version",
                key="version",
                expected=VERSION,
                found=doc.get("version"),
            )
        arrays = {}
        for name in FIELDS:
            values = doc.get(name)
            if not isinstance(values, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in values
            ):
                raise DataError("normaliser field must be a list of numbers", key=name)
            arrays[name] = np.asarray(values, dtype=np.float32)
        return cls(**arrays)

    def save(self, path: str | Path) -> Path:
        """Write strict JSON atomically (temporary file in the same folder, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.to_dict(), allow_nan=False)
        return write_atomic(path, text.encode("utf-8"))

    @classmethod
    def load(cls, path: str | Path) -> Normalizer:
        try:
            text = Path(path).read_text(encoding="utf-8")
            doc = json.loads(text, parse_constant=_reject_constant)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise DataError(f"cannot read normaliser: {exc}", file=path) from exc
        try:
            return cls.from_dict(doc)
        except DataError as exc:
            raise DataError(
                exc.message, file=path, key=exc.key, expected=exc.expected, found=exc.found
            ) from exc

    # ------------------------------------------------------------------ statistics

    @classmethod
    def compute(
        cls, source: Any, indices: Sequence[int] | None = None, min_std: float | None = None
    ) -> Normalizer:
        """One streaming pass over a PhraseDataset, a PhraseLoader or an iterable of batches.

        * ``PhraseDataset``: its prepared (resampled, un-augmented) samples, its own indices
          (or ``indices``, positions in the dataset);
        * ``PhraseLoader``: native-rate arrays of ``indices`` (default: every phrase with motion);
        * an iterable of batch dicts with ``motion (B, 25, F)`` and ``audio (B, D, F)`` tensors.
        """
        if min_std is None:
            data = getattr(source, "data", None)
            min_std = (
                data.norm_min_std if isinstance(data, DataConfig) else DataConfig().norm_min_std
            )
        motion, audio = RunningMoments(), RunningMoments()
        for m, a in _pairs(source, indices):
            motion.update(m)
            audio.update(a)
        motion_mean, motion_std = motion.result(min_std)
        audio_mean, audio_std = audio.result(min_std)
        return cls(motion_mean, motion_std, audio_mean, audio_std)


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} is not allowed")


def _pairs(source: Any, indices: Sequence[int] | None) -> Iterable[tuple[np.ndarray, np.ndarray]]:
    """Time-major ``(motion (N, 25), audio (N, D))`` chunks, one phrase or batch at a time."""
    if hasattr(source, "sample_arrays"):  # PhraseDataset
        for pos in range(len(source)) if indices is None else indices:
            prepared = source.sample_arrays(pos)
            yield prepared.motion, prepared.audio
    elif hasattr(source, "load") and hasattr(source, "has_motion"):  # PhraseLoader
        chosen = [i for i in range(len(source)) if source.has_motion(i)]
        for i in chosen if indices is None else indices:
            sample = source.load(i).to_training_sample()
            yield sample.motion, sample.audio
    else:
        for batch in source:
            yield _rows(batch["motion"]), _rows(batch["audio"])


def _rows(x: Any) -> np.ndarray:
    """Channel-first ``(B, C, F)`` tensor or array -> ``(B * F, C)`` NumPy rows."""
    arr = x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)
    if arr.ndim != 3:
        raise ShapeError("batches must be channel-first (B, C, F)", found=arr.shape)
    return arr.transpose(0, 2, 1).reshape(-1, arr.shape[1])


def _apply(x: Any, mean: np.ndarray, std: np.ndarray, inverse: bool) -> Any:
    channels = mean.shape[0]
    if hasattr(x, "detach"):  # torch: channel-first (B, C, T) or (C, T)
        import torch

        if x.ndim < 2 or x.shape[-2] != channels:
            raise ShapeError(
                "tensor must be channel-first (B, C, T)",
                expected=f"(B, {channels}, T)",
                found=tuple(x.shape),
            )
        m = torch.as_tensor(mean, device=x.device, dtype=x.dtype).view(-1, 1)
        s = torch.as_tensor(std, device=x.device, dtype=x.dtype).view(-1, 1)
        return x * s + m if inverse else (x - m) / s
    arr = np.asarray(x)
    if arr.ndim < 1 or arr.shape[-1] != channels:
        raise ShapeError(
            "array must be time-major (..., T, C)", expected=f"(T, {channels})", found=arr.shape
        )
    return arr * std + mean if inverse else (arr - mean) / std
