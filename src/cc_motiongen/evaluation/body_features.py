"""AIST++'s motion features of a body: kinetic (72-d) and geometric (32-d), on SMPL's 24 joints.

Li et al., "AI Choreographer" (AIST++, ICCV 2021) and Bailando (Siyao et al., CVPR 2022)
compare dances by the Fréchet distance of two per-sequence feature vectors computed from the 24
SMPL joints (``render.smpl``: the CMU skeleton mapped onto them), positions in metres, y up,
relative to the first frame's root. Both are re-implemented here, vectorised over frames, from
the published definitions (fairmotion's ``kinetic.py``/``manual.py`` as AIST++ ships them):

**Kinetic** (3 per joint, joint-major: ``[h_0, v_0, e_0, h_1, ...]``), for frames
``i = 1 .. F-1``, window ``w = 2``, ``dt = 1 / fps``:

* ``v_i = mean_{k in K_i} (p_k - p_{k-1}) / dt`` over ``K_i = [max(1, i-w), min(F-1, i+w)]``;
  ``h = mean_i |v_i,xz|^2`` (horizontal kinetic energy), ``v = mean_i v_i,y^2`` (vertical);
* ``a_i = |mean_{k in A_i} (p_{k+1} - 2 p_k + p_{k-1}) / dt^2|`` over
  ``A_i = [max(1, i-w), min(F-2, i+w)]``; ``e = mean_i a_i`` (energy expenditure).

The published code computes the earlier velocity of the acceleration as
``p[k] - p[k-1] / frame_time`` (operator precedence: only ``p[k-1]`` is divided), which makes
``e`` depend on where the body stands; here it is ``(p[k] - p[k-1]) / dt``. With the fix, and at
30 fps (AIST++: 60), the figures are not comparable with published ones.

**Geometric** (Müller et al.'s boolean relational features, "Efficient content-based retrieval
of motion capture data", SIGGRAPH 2005, as AIST++ selects 32 of them): per frame ``i >= 1``
each feature is a boolean of joint positions at ``i`` (and ``i - 1`` for velocities); the
vector is the fraction of frames where each holds. Thresholds are multiples of SMPL's humerus
length ``hl``, shoulder width ``sw`` and hip width ``hw`` (the published constants). Velocities
divide by the true frame time (the published code divides by 1/120 s at any rate). The
published ``f_move`` takes four joint names but measures the third's velocity (relative to the
first, along first -> second); that is kept, so its features 5 and 6 (named for the wrists) both
measure the chest, as in the published figures.
"""

from __future__ import annotations

import numpy as np

from cc_motiongen.errors import ShapeError
from cc_motiongen.render.smpl import SMPL24_NAMES

WINDOW = 2
MIN_FRAMES = 4
KINETIC_DIM = 72
GEOMETRIC_DIM = 32
HL = 0.25684  # SMPL humerus length, m (distance of its rest shoulder and elbow)
SW = 0.39084  # shoulder width
HW = 0.11925  # hip width
J = {name: k for k, name in enumerate(SMPL24_NAMES)}


def _check(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (24, 3) or p.shape[0] < MIN_FRAMES:
        raise ShapeError(
            "body features need SMPL-24 joint paths",
            key="positions",
            expected=f"(F >= {MIN_FRAMES}, 24, 3)",
            found=p.shape,
        )
    return p - p[:1, :1]  # relative to the first frame's root


def _window_means(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``(len(lo), ...)``: the mean of ``x[lo_i .. hi_i]`` (inclusive) along axis 0."""
    c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
    count = (hi - lo + 1).reshape(-1, *([1] * (x.ndim - 1)))
    return (c[hi + 1] - c[lo]) / count


def kinetic_features(positions: np.ndarray, fps: float) -> np.ndarray:
    """``(F, 24, 3)`` -> ``(72,)``: horizontal and vertical kinetic energy and energy
    expenditure of every joint (module docstring; the acceleration's precedence bug fixed)."""
    p = _check(positions)
    frames, dt = p.shape[0], 1.0 / fps
    i = np.arange(1, frames)
    step = np.diff(p, axis=0) / dt  # step[k - 1] = (p_k - p_{k-1}) / dt, k = 1 .. F-1
    v = _window_means(step, np.maximum(1, i - WINDOW) - 1, np.minimum(frames - 1, i + WINDOW) - 1)
    accel = np.diff(p, n=2, axis=0) / dt**2  # accel[k - 1] at k = 1 .. F-2
    a = _window_means(accel, np.maximum(1, i - WINDOW) - 1, np.minimum(frames - 2, i + WINDOW) - 1)
    horizontal = np.mean(v[..., 0] ** 2 + v[..., 2] ** 2, axis=0)
    vertical = np.mean(v[..., 1] ** 2, axis=0)
    expenditure = np.mean(np.linalg.norm(a, axis=-1), axis=0)
    return np.stack([horizontal, vertical, expenditure], axis=1).ravel()


# ---------------------------------------------------------------- geometric


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def _unit_along(v: np.ndarray, d: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return _dot(v, d) / np.linalg.norm(d, axis=-1)


class _Frames:
    """Joint positions of frames ``1 .. F-1`` (``now``) and ``0 .. F-2`` (``prev``)."""

    def __init__(self, p: np.ndarray, fps: float) -> None:
        self.now, self.prev, self.dt = p[1:], p[:-1], 1.0 / fps
        n = self.now.shape[0]
        self.special = {
            "zero": np.zeros((n, 3)),
            "y_unit": np.tile([0.0, 1.0, 0.0], (n, 1)),
            "minus_y_unit": np.tile([0.0, -1.0, 0.0], (n, 1)),
            "y_min": np.stack([np.zeros(n), self.now[..., 1].min(axis=1), np.zeros(n)], 1),
        }

    def at(self, name: str) -> np.ndarray:
        return self.special[name] if name in self.special else self.now[:, J[name]]

    def before(self, name: str) -> np.ndarray:
        return self.prev[:, J[name]]

    def move(self, j1: str, j2: str, j3: str, threshold: float) -> np.ndarray:
        """j3's velocity relative to j1, along j1 -> j2, above the threshold (m/s)."""
        rel = (self.at(j3) - self.at(j1)) - (self.before(j3) - self.before(j1))
        return _unit_along(rel, self.at(j2) - self.at(j1)) / self.dt > threshold

    def nmove(self, j1: str, j2: str, j3: str, j4: str, threshold: float) -> np.ndarray:
        """j4's velocity relative to j1, along the normal of the plane (j1, j2, j3)."""
        rel = (self.at(j4) - self.at(j1)) - (self.before(j4) - self.before(j1))
        normal = np.cross(self.at(j3) - self.at(j1), self.at(j2) - self.at(j1))
        return _unit_along(rel, normal) / self.dt > threshold

    def plane(self, j1: str, j2: str, j3: str, j4: str, threshold: float) -> np.ndarray:
        """j4's signed distance from the plane through j1, j2, j3 above the threshold."""
        a = self.at(j1)
        normal = np.cross(self.at(j3) - a, self.at(j2) - a)
        return _unit_along(self.at(j4) - a, normal) > threshold

    def nplane(self, n1: str, n2: str, j3: str, j4: str, threshold: float) -> np.ndarray:
        """j4's distance from the plane through j3 with normal n1 -> n2 above the threshold."""
        return _unit_along(self.at(j4) - self.at(j3), self.at(n2) - self.at(n1)) > threshold

    def angle(self, j1: str, j2: str, j3: str, j4: str, low: float, high: float) -> np.ndarray:
        """The angle of j1 -> j2 and j3 -> j4 strictly inside (low, high) degrees."""
        a, b = self.at(j2) - self.at(j1), self.at(j4) - self.at(j3)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = _dot(a, b) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
        deg = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        return (deg > low) & (deg < high)

    def fast(self, j: str, threshold: float) -> np.ndarray:
        """The joint's speed above the threshold (m/s)."""
        return np.linalg.norm(self.at(j) - self.before(j), axis=-1) / self.dt > threshold


def geometric_features(positions: np.ndarray, fps: float) -> np.ndarray:
    """``(F, 24, 3)`` -> ``(32,)``: the fraction of frames where each relation holds."""
    f = _Frames(_check(positions), fps)
    rows = [
        f.nmove("neck", "right_hip", "left_hip", "right_wrist", 1.8 * HL),
        f.nmove("neck", "left_hip", "right_hip", "left_wrist", 1.8 * HL),
        f.nplane("spine3", "neck", "neck", "right_wrist", 0.2 * HL),
        f.nplane("spine3", "neck", "neck", "left_wrist", 0.2 * HL),
        f.move("spine1", "spine3", "spine3", 1.8 * HL),  # as published: the chest, not a wrist
        f.move("spine1", "spine3", "spine3", 1.8 * HL),
        f.angle("right_elbow", "right_shoulder", "right_elbow", "right_wrist", 0, 110),
        f.angle("left_elbow", "left_shoulder", "left_elbow", "left_wrist", 0, 110),
        f.nplane("left_shoulder", "right_shoulder", "left_wrist", "right_wrist", 2.5 * SW),
        f.move("left_wrist", "right_wrist", "right_wrist", 1.4 * HL),
        f.move("right_wrist", "pelvis", "left_wrist", 1.4 * HL),
        f.move("left_wrist", "pelvis", "right_wrist", 1.4 * HL),
        f.fast("right_wrist", 2.5 * HL),
        f.fast("left_wrist", 2.5 * HL),
        f.plane("pelvis", "left_hip", "left_foot", "right_ankle", 0.38 * HL),
        f.plane("pelvis", "right_hip", "right_foot", "left_ankle", 0.38 * HL),
        f.nplane("zero", "y_unit", "y_min", "right_ankle", 1.2 * HL),
        f.nplane("zero", "y_unit", "y_min", "left_ankle", 1.2 * HL),
        f.nplane("left_hip", "right_hip", "left_ankle", "right_ankle", 2.1 * HW),
        f.angle("right_knee", "right_hip", "right_knee", "right_ankle", 0, 110),
        f.angle("left_knee", "left_hip", "left_knee", "left_ankle", 0, 110),
        f.fast("right_ankle", 2.5 * HL),
        f.fast("left_ankle", 2.5 * HL),
        f.angle("neck", "pelvis", "right_shoulder", "right_elbow", 25, 180),
        f.angle("neck", "pelvis", "left_shoulder", "left_elbow", 25, 180),
        f.angle("neck", "pelvis", "right_hip", "right_knee", 50, 180),
        f.angle("neck", "pelvis", "left_hip", "left_knee", 50, 180),
        f.plane("right_ankle", "neck", "left_ankle", "pelvis", 0.5 * HL),
        f.angle("neck", "pelvis", "zero", "y_unit", 70, 110),
        f.nplane("zero", "minus_y_unit", "y_min", "right_wrist", -1.2 * HL),
        f.nplane("zero", "minus_y_unit", "y_min", "left_wrist", -1.2 * HL),
        f.fast("pelvis", 2.3 * HL),
    ]
    return np.stack(rows, axis=1).mean(axis=0)
