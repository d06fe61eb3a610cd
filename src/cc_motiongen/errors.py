"""Typed errors of the package: errors that teach.

Every error derives from :class:`CCMGError` and can carry the file, the key, what was expected and
what was found. The CLI prints ``str(error)`` as one line and exits non-zero.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


class CCMGError(Exception):
    """Base error of cc_motiongen: a message plus optional file, key, expected and found."""

    def __init__(
        self,
        message: str,
        *,
        file: str | Path | None = None,
        key: str | None = None,
        expected: Any = None,
        found: Any = None,
    ) -> None:
        self.message = message
        self.file = None if file is None else str(file)
        self.key = key
        self.expected = expected
        self.found = found
        super().__init__(self._render())

    def _render(self) -> str:
        parts = [self.message]
        if self.file is not None:
            parts.append(f"file: {self.file}")
        if self.key is not None:
            parts.append(f"key: {self.key}")
        if self.expected is not None:
            parts.append(f"expected: {self.expected}")
        if self.found is not None:
            parts.append(f"found: {self.found}")
        return " | ".join(parts)


class ConfigError(CCMGError):
    """A configuration value, key or file is invalid."""


class DataError(CCMGError):
    """A data file (metadata, features, motion, BVH, audio) is missing, malformed or hostile."""


class AudioError(DataError):
    """An audio file cannot be decoded, or is silent, too short or non-finite."""


class CheckpointError(CCMGError):
    """A checkpoint or exported model is missing, incomplete, corrupt or unsafe."""


class TrainingDivergedError(CCMGError):
    """The training loss became non-finite; the last good checkpoint is left intact."""

    def __init__(self, step: int, loss: float, *, file: str | Path | None = None) -> None:
        self.step = step
        self.loss = loss
        super().__init__(
            f"training diverged at optimizer step {step}: loss is {loss}; "
            "lower training.lr or enable gradient clipping (training.grad_clip)",
            file=file,
        )


class ShapeError(CCMGError, ValueError):
    """A tensor or array has the wrong shape at a module boundary."""


class DistributedError(CCMGError):
    """Distributed set-up failed or a rank died."""
