"""A phrase in its own floor frame: the root at the origin of the floor, facing +z, at one frame.

Where a dancer stands and which way they face when a phrase begins is not in the music: a model
trained on world coordinates can only learn their average over the corpus, and its x0 estimate
regresses to it (a root that hardly travels, a heading that wobbles about the mean quaternion;
docs/training.md, "The floor frame"). Phrases are therefore learned in their *floor frame*
(as motion-matching and dance-synthesis systems learn root motion relative to the character,
e.g. Holden et al., Phase-Functioned Neural Networks for Character Control, 2017): the frame on
the floor whose origin is the root's horizontal position at a chosen frame and whose +z is the
root's heading there (the yaw of the body's forward axis ``R(q) e_z`` about y). The height,
the tilt, the timing and every scalar channel are untouched.

The change of frame is a rigid motion of the floor, so it keeps the latent contract exactly:
position ``p -> R (p - o)``, velocity, acceleration, angular velocity and curvature ``-> R x``,
orientation ``q -> r q`` (``R``, ``r``: the yaw rotation by ``-heading`` as a matrix and a
quaternion), and :func:`from_floor` is its inverse. A generated phrase comes out of the model in
its floor frame; a song places each phrase at the pose where the previous one ended.

Layout: time-major ``(F, 25)`` NumPy motion (``MotionDim``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cc_motiongen.data.latents import quat_multiply
from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim

VECTORS = (
    MotionDim.POSITION,
    MotionDim.VELOCITY,
    MotionDim.ACCELERATION,
    MotionDim.ANGULAR_VELOCITY,
    MotionDim.CURVATURE,
)
NORM_FLOOR = 1e-12


@dataclass(frozen=True)
class FloorFrame:
    """A frame on the floor: ``origin`` (x, z) in metres and ``heading`` (rad about y, 0: +z)."""

    origin: tuple[float, float]
    heading: float

    @property
    def is_identity(self) -> bool:
        """The world frame itself (moving into it changes nothing)."""
        return self.origin == (0.0, 0.0) and self.heading == 0.0


def heading_of(q: np.ndarray) -> float:
    """Yaw (rad) of the body's forward axis ``R(q) e_z`` about y, of one ``(4,)`` (w, x, y, z)."""
    w, x, y, z = np.asarray(q, np.float64) / max(float(np.linalg.norm(q)), NORM_FLOOR)
    return float(np.arctan2(2.0 * (x * z + w * y), 1.0 - 2.0 * (x * x + y * y)))


def frame_at(motion: np.ndarray, frame: int = 0) -> FloorFrame:
    """The floor frame of ``motion (F, 25)`` at ``frame`` (its root's floor point and heading)."""
    _check(motion)
    row = np.asarray(motion[frame], np.float64)
    return FloorFrame((float(row[0]), float(row[2])), heading_of(row[MotionDim.QUATERNION]))


def _yaw(motion: np.ndarray, angle: float) -> np.ndarray:
    """``motion`` rotated by ``angle`` (rad) about the vertical axis through the origin."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # R_y(angle): e_z -> (s, 0, c)
    out = np.array(motion, dtype=np.float64, copy=True)
    for group in VECTORS:
        out[:, group] = out[:, group] @ rot.T
    r = np.array([np.cos(angle / 2.0), 0.0, np.sin(angle / 2.0), 0.0])
    out[:, MotionDim.QUATERNION] = quat_multiply(r[None], out[:, MotionDim.QUATERNION])
    return out


def to_floor(motion: np.ndarray, frame: FloorFrame) -> np.ndarray:
    """``motion (F, 25)`` expressed in ``frame`` (same dtype)."""
    _check(motion)
    shifted = np.array(motion, dtype=np.float64, copy=True)
    shifted[:, 0] -= frame.origin[0]
    shifted[:, 2] -= frame.origin[1]
    return _yaw(shifted, -frame.heading).astype(motion.dtype)


def from_floor(motion: np.ndarray, frame: FloorFrame) -> np.ndarray:
    """The inverse of :func:`to_floor`: ``motion`` given in ``frame``, back in the world."""
    _check(motion)
    out = _yaw(motion, frame.heading)
    out[:, 0] += frame.origin[0]
    out[:, 2] += frame.origin[1]
    return out.astype(motion.dtype)


def in_own_floor(motion: np.ndarray) -> np.ndarray:
    """``motion`` in the floor frame of its first frame (a training phrase)."""
    return to_floor(motion, frame_at(motion, 0))


def _check(motion: np.ndarray) -> None:
    if motion.ndim != 2 or motion.shape[1] != MotionDim.CHANNELS or motion.shape[0] < 1:
        raise ShapeError(
            "a floor frame needs time-major motion", expected="(F >= 1, 25)", found=motion.shape
        )
