"""Bad input to the decoder and the exporters, refused with one clear error.

A latent must be a finite ``(F, 25)`` float array with F >= 2 and unit-normable quaternions; an
fps must be a positive finite number. Each error names the file and what was found.
"""

from __future__ import annotations

import math

import numpy as np

from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.types import MotionDim

MIN_QUAT_NORM = 1e-6


def check_latent(z: object, source: str) -> np.ndarray:
    """The latent as float64 ``(F, 25)``, or a typed error naming ``source`` and what was wrong."""
    arr = np.asarray(z)
    if arr.ndim != 2 or arr.shape[1] != MotionDim.CHANNELS or arr.shape[0] < 2:
        raise ShapeError(
            "a motion latent must be (F, 25) with F >= 2",
            file=source,
            expected=f"(F >= 2, {MotionDim.CHANNELS})",
            found=arr.shape,
        )
    if not np.issubdtype(arr.dtype, np.floating):
        raise DataError(
            "a motion latent must be a float array",
            file=source,
            expected="float16/32/64",
            found=arr.dtype,
        )
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise DataError(
            "the motion latent has non-finite frames",
            file=source,
            expected="finite values",
            found=f"{bad.size} frames, first {int(bad[0])}",
        )
    norms = np.linalg.norm(arr[:, MotionDim.QUATERNION], axis=1)
    zero = np.flatnonzero(norms < MIN_QUAT_NORM)
    if zero.size:
        raise DataError(
            "the motion latent has quaternions of zero norm",
            file=source,
            key="quaternion (channels 9-12)",
            expected="non-zero norm",
            found=f"{zero.size} frames, first {int(zero[0])}",
        )
    return arr.astype(np.float64)


def check_fps(fps: object, source: str) -> float:
    """A positive finite frame rate, or a typed error."""
    try:
        value = float(fps)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise DataError(
            "the frame rate must be a positive number",
            file=source,
            key="fps",
            expected="> 0",
            found=fps,
        )
    return value
