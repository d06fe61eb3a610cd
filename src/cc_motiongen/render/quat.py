"""Vectorised unit quaternions ``(..., 4)`` (w, x, y, z) for the decoder: products, blends,
heading, swing-twist. Broadcasting over any leading shape."""

from __future__ import annotations

import numpy as np

from cc_motiongen.data.latents import quat_conjugate, quat_multiply, quat_normalize

UP = np.array([0.0, 1.0, 0.0])

# the latent contract's quaternion algebra, under the decoder's short names
mul = quat_multiply  # Hamilton product a b (apply b first)
conj = quat_conjugate
normalize = quat_normalize


def nlerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised linear blend from a (t = 0) to b (t = 1) on the short arc; t ``(...,)``."""
    sign = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return normalize(a * (1 - t[..., None]) + b * sign * t[..., None])


def from_yaw(yaw: np.ndarray) -> np.ndarray:
    """Rotations by ``yaw`` radians about +y."""
    half = 0.5 * np.asarray(yaw)
    zero = np.zeros_like(half)
    return np.stack([np.cos(half), zero, np.sin(half), zero], axis=-1)


def heading(q: np.ndarray) -> np.ndarray:
    """Yaw of the body's forward axis (+z rotated), radians: ``atan2(f_x, f_z)``."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    fx = 2 * (x * z + w * y)
    fz = 1 - 2 * (x * x + y * y)
    return np.arctan2(fx, fz)


def to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(normalize(q), -1, 0)
    return np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def to_rotvec(q: np.ndarray) -> np.ndarray:
    q = normalize(q) * np.where(q[..., :1] < 0, -1.0, 1.0)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2 * np.arctan2(s, q[..., :1])
    return q[..., 1:] * np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)


def from_rotvec(r: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    axis = r / np.maximum(angle, 1e-12)
    return np.concatenate([np.cos(angle / 2), axis * np.sin(angle / 2)], axis=-1)


def swing_twist(q: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``q = swing * twist`` with twist about the unit ``axis`` ``(..., 3)``: (swing angle,
    signed twist angle), radians."""
    q = normalize(q)
    proj = np.sum(q[..., 1:] * axis, axis=-1)
    twist = normalize(np.concatenate([q[..., :1], proj[..., None] * axis], axis=-1))
    twist_angle = 2 * np.arctan2(np.sum(twist[..., 1:] * axis, axis=-1), twist[..., 0])
    twist_angle = (twist_angle + np.pi) % (2 * np.pi) - np.pi
    swing = mul(q, conj(twist))
    swing_angle = 2 * np.arccos(np.clip(np.abs(swing[..., 0]), 0.0, 1.0))
    return swing_angle, twist_angle


def clamp_swing_twist(
    q: np.ndarray, axis: np.ndarray, swing_max: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """``q`` with its swing angle at most ``swing_max`` and its twist about ``axis`` inside
    ``[low, high]`` (radians; arrays broadcast against ``q[..., 0]``)."""
    q = normalize(q)
    proj = np.sum(q[..., 1:] * axis, axis=-1)
    twist = normalize(np.concatenate([q[..., :1], proj[..., None] * axis], axis=-1))
    swing = mul(q, conj(twist))
    t_angle = 2 * np.arctan2(np.sum(twist[..., 1:] * axis, axis=-1), twist[..., 0])
    t_angle = (t_angle + np.pi) % (2 * np.pi) - np.pi
    t_angle = np.clip(t_angle, low, high)
    s_vec = to_rotvec(swing)
    s_angle = np.linalg.norm(s_vec, axis=-1, keepdims=True)
    s_vec = s_vec * np.minimum(1.0, swing_max[..., None] / np.maximum(s_angle, 1e-12))
    return mul(from_rotvec(s_vec), from_rotvec(t_angle[..., None] * axis))


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions (Shepperd's method, w >= 0)."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cands = np.stack(
        [
            np.stack(
                [
                    1 + trace,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        axis=-2,
    )  # (..., 4, 4): row k is 4 q_k q (unnormalised), best conditioned where q_k is largest
    pick = np.argmax(np.stack([trace, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    q = normalize(q)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)
