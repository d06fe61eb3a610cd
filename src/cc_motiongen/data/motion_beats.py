"""The one definition of a beat in motion, on joint paths: a **kinematic beat** is a local
minimum of the body's speed, the mean over joints of each joint's speed after a Gaussian of
``KINEMATIC_SMOOTH_S`` (5 frames at 60 fps: Kim et al., "Rhythmic motion synthesis based on
motion beat analysis", SIGGRAPH 2003; AIST++, Li et al. 2021; Bailando, Siyao et al. 2022): a
hit, a stop, a change of direction.

It sits with the data because both sides read it: the decoder's motion database counts its
capture's beats by it (``render/database.py``, so the time warp puts on the latent's beats the
very speed minima a viewer sees) and the body measures score a decoded body by it
(``validation/body_beats.py``). Joint paths are ``(F, J, 3)`` world metres; frame ``i`` is at
``i / fps`` seconds.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from cc_motiongen.contract import time_derivative
from cc_motiongen.errors import DataError, ShapeError

KINEMATIC_SMOOTH_S = 5.0 / 60.0  # AIST++/Bailando: gaussian_filter(speed, 5) at 60 fps


def check_fps(fps: float) -> float:
    """A finite positive frame rate, or a DataError naming it."""
    if not np.isfinite(fps) or fps <= 0:
        raise DataError("frame rate must be finite and positive", key="fps", found=fps)
    return float(fps)


def check_joints(joints: np.ndarray, min_frames: int = 3) -> np.ndarray:
    """``(F, J, 3)`` finite float64 world positions with at least ``min_frames`` frames."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[2] != 3 or joints.shape[0] < min_frames:
        raise ShapeError(
            "joint paths must be (F, J, 3) metres",
            key="joints",
            expected=f"(F >= {min_frames}, J, 3)",
            found=joints.shape,
        )
    if not np.isfinite(joints).all():
        raise ShapeError("joint paths must be finite", key="joints", found="non-finite values")
    return joints


def local_minima(x: np.ndarray) -> np.ndarray:
    """Strict local minima of ``(N, F)`` (``scipy.signal.argrelextrema(x, np.less)``)."""
    low = np.zeros(x.shape, dtype=bool)
    low[..., 1:-1] = (x[..., 1:-1] < x[..., :-2]) & (x[..., 1:-1] < x[..., 2:])
    return low


def mean_joint_speed(joints: np.ndarray, fps: float) -> np.ndarray:
    """``(F,)`` mean over joints of the speed (m/s), by the latent contract's derivative."""
    joints = check_joints(joints)
    velocity = time_derivative(joints.reshape(joints.shape[0], -1), check_fps(fps))
    return np.linalg.norm(velocity.reshape(joints.shape), axis=-1).mean(axis=1)


def body_kinematic_beats(
    joints: np.ndarray, fps: float, smooth_s: float = KINEMATIC_SMOOTH_S
) -> np.ndarray:
    """Times (s) of the local minima of the smoothed mean joint speed."""
    speed = mean_joint_speed(joints, fps)
    if smooth_s * fps > 0:
        speed = gaussian_filter1d(speed, smooth_s * fps, mode="reflect")
    return np.flatnonzero(local_minima(speed[None])[0]) / fps


def beat_count(times: np.ndarray, beats: np.ndarray) -> np.ndarray:
    """Unwrapped beats elapsed at ``times`` (0 on the first beat, linear between beats),
    extrapolated at the ends; ``beats`` needs two or more."""
    beats = np.asarray(beats, dtype=np.float64)
    if beats.size < 2:
        raise ShapeError("a beat count needs at least two beats", expected=">= 2", found=beats.size)
    k = np.clip(np.searchsorted(beats, times, side="right") - 1, 0, beats.size - 2)
    return k + (times - beats[k]) / (beats[k + 1] - beats[k])
