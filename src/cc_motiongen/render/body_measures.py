"""Measures of a body in motion, from world joint paths ``(F, J, 3)`` (metres, y up, floor at
y = 0): what a viewer sees that a latent's figures do not say.

* **foot skating** (Lodge's contact test): a foot is in contact when its ankle is within 8 cm and
  its toe within 5 cm of the floor; a contact frame slides when the toe moves more than 1 cm per
  frame at 30 fps (0.3 m/s) horizontally. ``skating`` gives the sliding share of contact frames
  and the toes' mean horizontal speed in contact;
* **head against the upper torso**: the angle between Chest -> Neck and Head -> its end site;
* **wrist distance** (median) and **hands above shoulders** (share of frames with a wrist above
  its shoulder);
* **jitter**: the mean magnitude of the second difference (x fps^2, m/s^2) of what a Gaussian
  of 2 frames (at 30 fps) leaves of every joint path;
* **hips**: median horizontal speed and median turn rate of the root's heading.

Joints are found by CMU name (``Head_end`` is the Head's end site); every function takes the
paths and the names, so a BVH read by any reader can be measured the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

CONTACT_ANKLE_M = 0.08
CONTACT_TOE_M = 0.05
SLIDE_M_PER_FRAME_30 = 0.01
JITTER_SIGMA_S = 2.0 / 30.0
FEET = (("LeftAnkle", "LeftToe"), ("RightAnkle", "RightToe"))


@dataclass(frozen=True)
class BodyMeasures:
    sliding: float  # share of contact frames that slide
    contact_speed: float  # m/s, toes' mean horizontal speed in contact
    head_p95: float  # degrees
    head_max: float
    wrist_distance: float  # m, median
    hands_up: float  # share of frames with a wrist above its shoulder
    jitter: float  # m/s^2
    hip_speed: float  # m/s, median horizontal
    turn_rate: float  # deg/s, median |d heading / dt|


def _at(joints: np.ndarray, names: list[str] | tuple[str, ...], name: str) -> np.ndarray:
    return joints[:, list(names).index(name)]


def skating(
    joints: np.ndarray, names: list[str] | tuple[str, ...], fps: float
) -> tuple[float, float]:
    """(sliding share of contact frames, mean toe speed in contact m/s), Lodge's test."""
    slid, speeds, contact_frames = 0, [], 0
    for ankle, toe in FEET:
        a, t = _at(joints, names, ankle), _at(joints, names, toe)
        step = np.zeros(t.shape[0])
        step[1:] = np.linalg.norm(np.diff(t[:, [0, 2]], axis=0), axis=1)
        contact = (a[:, 1] < CONTACT_ANKLE_M) & (t[:, 1] < CONTACT_TOE_M)
        contact[0] = False
        per_frame_30 = step * fps / 30.0
        slid += int(np.count_nonzero(per_frame_30[contact] > SLIDE_M_PER_FRAME_30))
        speeds.append(step[contact] * fps)
        contact_frames += int(contact.sum())
    if contact_frames == 0:
        return 0.0, 0.0
    return slid / contact_frames, float(np.concatenate(speeds).mean())


def head_angle(joints: np.ndarray, names: list[str] | tuple[str, ...]) -> np.ndarray:
    """``(F,)`` degrees between Chest -> Neck and Head -> its end site."""
    torso = _at(joints, names, "Neck") - _at(joints, names, "Chest")
    head = _at(joints, names, "Head_end") - _at(joints, names, "Head")
    cos = np.sum(torso * head, 1) / (
        np.linalg.norm(torso, axis=1) * np.linalg.norm(head, axis=1) + 1e-12
    )
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def jitter(joints: np.ndarray, fps: float) -> float:
    """Mean |second difference| x fps^2 of the joint paths' high-frequency residual."""
    residual = joints - gaussian_filter1d(joints, JITTER_SIGMA_S * fps, axis=0, mode="nearest")
    second = residual[2:] - 2 * residual[1:-1] + residual[:-2]
    return float(np.linalg.norm(second, axis=2).mean() * fps**2)


def hips(joints: np.ndarray, names: list[str] | tuple[str, ...], fps: float) -> tuple[float, float]:
    """(median horizontal hip speed m/s, median turn rate deg/s; heading from the hip line)."""
    root = joints[:, 0]
    speed = np.linalg.norm(np.gradient(root[:, [0, 2]], axis=0), axis=1) * fps
    side = _at(joints, names, "LeftHip") - _at(joints, names, "RightHip")
    heading = np.unwrap(np.arctan2(-side[:, 2], side[:, 0]))
    turn = np.abs(np.gradient(heading)) * fps
    return float(np.median(speed)), float(np.degrees(np.median(turn)))


def measure_body(
    joints: np.ndarray, names: list[str] | tuple[str, ...], fps: float
) -> BodyMeasures:
    """Every measure of the module for one motion."""
    slide, contact_speed = skating(joints, names, fps)
    head = head_angle(joints, names)
    lw, rw = _at(joints, names, "LeftWrist"), _at(joints, names, "RightWrist")
    ls, rs = _at(joints, names, "LeftShoulder"), _at(joints, names, "RightShoulder")
    up = (lw[:, 1] > ls[:, 1]) | (rw[:, 1] > rs[:, 1])
    speed, turn = hips(joints, names, fps)
    return BodyMeasures(
        sliding=slide,
        contact_speed=contact_speed,
        head_p95=float(np.percentile(head, 95)),
        head_max=float(head.max()),
        wrist_distance=float(np.median(np.linalg.norm(lw - rw, axis=1))),
        hands_up=float(up.mean()),
        jitter=jitter(joints, fps),
        hip_speed=speed,
        turn_rate=turn,
    )
