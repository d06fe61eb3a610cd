"""The motion-matching features (Clavet 2016; Holden et al., Learned Motion Matching, 2020).

Two parts per frame, standardised by the database's mean and std and weighted by group:

* **latent part** ``(F, 19)``, computed the same way from a latent ``(F, 25)`` and from the
  database takes' own latents (the encoder's): root velocity in the body's frame (x, z) and
  vertical, turn rate, tension, log momentum, stability, |curvature|, the root's future
  positions in today's body frame at 1/3, 2/3 and 1 s, the future facing change at those times,
  and the position within the beat (cos, sin of 2 pi phase);
* **pose part** ``(F, 13)``, database only (the query takes the pose playing now): both ankles'
  positions and velocities in the body frame, and the hip height.
"""

from __future__ import annotations

import numpy as np

from cc_motiongen.contract import time_derivative
from cc_motiongen.render import quat
from cc_motiongen.types import MotionDim

FUTURE_S = (1.0 / 3.0, 2.0 / 3.0, 1.0)
MOMENTUM_SCALE = 0.05  # m^2/s^2: log1p(momentum / scale)
LATENT_GROUPS = {  # name: (columns, weight)
    "velocity": (slice(0, 3), 1.0),
    "turn": (slice(3, 4), 1.0),
    "tension": (slice(4, 5), 1.5),
    "momentum": (slice(5, 6), 1.5),
    "stability": (slice(6, 7), 0.7),
    "curvature": (slice(7, 8), 0.3),
    "trajectory": (slice(8, 14), 1.0),
    "facing": (slice(14, 17), 1.0),
    "phase": (slice(17, 19), 1.2),
}
POSE_WEIGHT = 1.5
LATENT_DIM, POSE_DIM = 19, 13


def body_frame(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Horizontal (x, z) of world vectors ``(F, 3)`` turned into the body frame of ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[:, 0] - s * v[:, 2], s * v[:, 0] + c * v[:, 2]], axis=1)


def root_yaw(z: np.ndarray) -> np.ndarray:
    """``(F,)`` unwrapped heading of a latent's root quaternion, radians."""
    return np.unwrap(quat.heading(quat.normalize(z[:, MotionDim.QUATERNION])))


def latent_features(z: np.ndarray, fps: float) -> np.ndarray:
    """``(F, 19)`` the latent part of a latent ``(F, 25)`` at ``fps`` (raw, not standardised)."""
    frames = z.shape[0]
    pos = z[:, MotionDim.POSITION].astype(np.float64)
    yaw = root_yaw(z)
    vel = time_derivative(pos, fps)
    turn = time_derivative(yaw[:, None], fps)
    cols = [
        body_frame(vel, yaw),
        vel[:, 1:2],
        turn,
        z[:, MotionDim.TENSION, None],
        np.log1p(np.maximum(z[:, MotionDim.MOMENTUM, None], 0.0) / MOMENTUM_SCALE),
        z[:, MotionDim.STABILITY, None],
        np.minimum(np.linalg.norm(z[:, MotionDim.CURVATURE], axis=1, keepdims=True), 5.0),
    ]
    ahead = [np.minimum(np.arange(frames) + round(s * fps), frames - 1) for s in FUTURE_S]
    cols += [body_frame(pos[k] - pos, yaw) for k in ahead]
    cols += [(yaw[k] - yaw)[:, None] for k in ahead]
    phase = 2 * np.pi * z[:, MotionDim.PHASE]
    cols += [np.cos(phase)[:, None], np.sin(phase)[:, None]]
    return np.concatenate(cols, axis=1)


def pose_features(root: np.ndarray, yaw: np.ndarray, ankles: np.ndarray, fps: float) -> np.ndarray:
    """``(F, 13)`` the pose part: ankles ``(F, 2, 3)`` relative to the root ``(F, 3)`` in the
    body frame (x, y, z), their body-frame velocities, the hip height."""
    cols = []
    for k in range(2):
        rel = ankles[:, k] - root
        cols.append(np.column_stack([body_frame(rel, yaw), rel[:, 1]]))
        vel = time_derivative(ankles[:, k], fps)
        cols.append(np.column_stack([body_frame(vel, yaw), vel[:, 1]]))
    cols.append(root[:, 1:2])
    out = np.concatenate(cols, axis=1)
    return out[:, [0, 1, 2, 6, 7, 8, 3, 4, 5, 9, 10, 11, 12]]


def latent_weights() -> np.ndarray:
    """``(19,)`` per-column weight of the latent part (group weight / sqrt(group size))."""
    w = np.zeros(LATENT_DIM)
    for cols, weight in LATENT_GROUPS.values():
        size = cols.stop - cols.start
        w[cols] = weight / np.sqrt(size)
    return w
