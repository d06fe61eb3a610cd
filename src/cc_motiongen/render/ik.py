"""Foot locking: planted feet stay where they touched down (two-bone leg IK, as in game engines).

For each foot, the database says when it is on the floor (``database.contacts``), and so does
a foot this low in the decoded pose (ankle within 8 cm, toe within 5 cm). When a contact
starts, the ball of the foot (the CMU ``Toe`` joint) is locked where it is; while the contact
lasts, the ankle goes to the locked ball plus the animation's ankle-to-ball vector, so the foot
keeps the capture's orientation and a supporting foot pivots about its ball (pirouettes). The
leg reaches it by the analytic two-bone solution: the knee bends to the hip-ankle distance, then
the thigh turns onto the target, keeping the knee's bending plane. A contact is released, and
blended back to the animation over ``RELEASE_S``, when the animation's ball drifts ``DRIFT_M``
from the lock, the contact ends, or the leg would over-stretch even with the hips dropped (they
drop by at most ``MAX_DROP_M``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from cc_motiongen.render.skeleton import Skeleton, fk_matrices

LEGS = (
    ("LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"),
    ("RightHip", "RightKnee", "RightAnkle", "RightToe"),
)
FOOT_JOINTS = ("LeftAnkle", "LeftToe", "LeftToe_end", "RightAnkle", "RightToe", "RightToe_end")
LOW_ANKLE_M, LOW_TOE_M = 0.08, 0.05  # a foot this low is planted too (Lodge's contact test)
RELEASE_S = 0.2
DRIFT_M = 0.5
MAX_DROP_M = 0.03
REACH = 0.999  # of the leg's full length
RELEASE_TRIES = 8


@dataclass(frozen=True)
class FootLock:
    root_position: np.ndarray  # (F, 3) with the hips' drop
    local: np.ndarray  # (F, R, 3, 3)
    locked: np.ndarray  # (F, 2) weight of each foot's lock
    drop: np.ndarray  # (F,) metres the hips were lowered
    lift: np.ndarray  # (F,) metres the body was raised to keep the feet above the floor
    out_of_reach: int  # frames a locked ankle could not be reached


def lock_weights(contact: np.ndarray, toe: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Per frame the lock weight ``(F,)`` (1 in contact, easing to 0 after it) and the locked
    ball position ``(F, 3)`` of one foot."""
    frames = contact.size
    weight, lock = np.zeros(frames), toe.copy()
    release = max(1, round(RELEASE_S * fps))
    i = 0
    while i < frames:
        if not contact[i]:
            i += 1
            continue
        here, j = toe[i].copy(), i
        while j < frames and contact[j] and np.linalg.norm((toe[j] - here)[[0, 2]]) < DRIFT_M:
            lock[j], weight[j] = here, 1.0
            j += 1
        k = 0
        while k < release and j + k < frames:
            if k > 0 and contact[j + k] and not contact[j + k - 1]:
                break  # a new contact begins: it locks afresh
            t = 1.0 - (k + 1) / (release + 1)
            lock[j + k], weight[j + k] = here, t * t * (3 - 2 * t)
            k += 1
        i = max(j + k, i + 1)
    return weight, lock


def _rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotations about unit axes ``(F, 3)`` by ``angle`` ``(F,)``."""
    k = axis
    zero = np.zeros_like(k[:, 0])
    skew = np.stack(
        [zero, -k[:, 2], k[:, 1], k[:, 2], zero, -k[:, 0], -k[:, 1], k[:, 0], zero], axis=1
    ).reshape(-1, 3, 3)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * skew + (1 - c) * (skew @ skew)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def two_bone(
    hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, target: np.ndarray, hinge: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World rotations ``(F, 3, 3)`` to apply to the thigh and to the shin so that the ankle
    reaches ``target`` (as far as the leg reaches), and whether it was out of reach ``(F,)``.
    ``hinge``: the knee's bending axis to use where the leg is straight."""
    l1 = np.linalg.norm(knee - hip, axis=1)
    l2 = np.linalg.norm(ankle - knee, axis=1)
    dist = np.linalg.norm(target - hip, axis=1)
    far = dist > REACH * (l1 + l2)
    d = np.clip(dist, np.abs(l1 - l2) + 1e-6, REACH * (l1 + l2))
    a, b = hip - knee, ankle - knee
    now = np.arccos(np.clip(np.sum(a * b, 1) / (l1 * l2), -1, 1))
    want = np.arccos(np.clip((l1**2 + l2**2 - d**2) / (2 * l1 * l2), -1, 1))
    axis = np.cross(a, b)
    straight = np.linalg.norm(axis, axis=1) < 1e-6
    along = _unit(b)
    square = hinge - np.sum(hinge * along, 1, keepdims=True) * along  # at right angles to the leg
    axis = np.where(straight[:, None], square, axis)
    r_knee = _rotation(_unit(axis), want - now)
    ankle1 = knee + np.einsum("fij,fj->fi", r_knee, b)
    u, v = _unit(ankle1 - hip), _unit(target - hip)
    cross = np.cross(u, v)
    sin = np.linalg.norm(cross, axis=1)
    angle = np.arctan2(sin, np.sum(u * v, 1))
    fallback = np.tile([1.0, 0.0, 0.0], (hip.shape[0], 1))
    r_hip = _rotation(np.where(sin[:, None] > 1e-9, _unit(cross), fallback), angle)
    return r_hip, r_hip @ r_knee, far


def _lift(feet: np.ndarray) -> np.ndarray:
    """``(F,)`` how far to raise the body so no foot joint ``(F, K, 3)`` is below the floor
    (a capture's feet dip a few cm where its floor differs), smoothed over time."""
    below = np.maximum(-feet[..., 1].min(axis=1), 0.0)
    return np.maximum(gaussian_filter1d(maximum_filter1d(below, 7), 2.0), below)


def _drop(
    hip: np.ndarray, target: np.ndarray, length: np.ndarray, weight: np.ndarray
) -> np.ndarray:
    """``(F,)`` how far the hips must come down for the leg to reach (0 where unlocked)."""
    horizontal = np.linalg.norm((target - hip)[:, [0, 2]], axis=1)
    reach = REACH * length
    rise = np.sqrt(np.maximum(reach**2 - horizontal**2, 0.0))
    need = hip[:, 1] - target[:, 1] - rise
    return np.where(weight > 0, np.maximum(need, 0.0), 0.0)


def _plan(
    pos: np.ndarray, legs: list[list[int]], planted: np.ndarray, fps: float
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray]:
    """Lock weights and ankle targets per leg, the hips' drop ``(F,)`` and the frames ``(F, 2)``
    where a locked ankle stays out of reach even so."""
    weights, targets, lengths = [], [], []
    for f, (h, k, a, t) in enumerate(legs):
        w, lock = lock_weights(planted[:, f], pos[:, t], fps)
        toe = w[:, None] * lock + (1 - w[:, None]) * pos[:, t]
        weights.append(w)
        targets.append(toe + pos[:, a] - pos[:, t])
        lengths.append(
            np.linalg.norm(pos[:, k] - pos[:, h], axis=1)
            + np.linalg.norm(pos[:, a] - pos[:, k], axis=1)
        )
    drop = np.zeros(pos.shape[0])
    for (h, _, _, _), w, target, length in zip(legs, weights, targets, lengths, strict=True):
        drop = np.maximum(drop, _drop(pos[:, h], target, length, w))
    drop = np.minimum(drop, MAX_DROP_M)
    drop = np.minimum(gaussian_filter1d(maximum_filter1d(drop, 5), 1.5), MAX_DROP_M)
    far = np.zeros(planted.shape, dtype=bool)
    down = drop[:, None] * np.array([0.0, 1.0, 0.0])
    for f, ((h, _, a, _), w, target, length) in enumerate(
        zip(legs, weights, targets, lengths, strict=True)
    ):
        hip = pos[:, h] - down
        far[:, f] = (w > 0) & (np.linalg.norm(target - hip, axis=1) > REACH * length)
        if far[:, f].any():  # ease toward the free foot (under the dropped hips) within reach
            i = far[:, f]
            s = _reachable(pos[i, a] - down[i], target[i], hip[i], REACH * length[i])
            target[i] = pos[i, a] - down[i] + s[:, None] * (target[i] - pos[i, a] + down[i])
            w[i] *= s
    return weights, targets, drop, far


def _reachable(
    free: np.ndarray, target: np.ndarray, hip: np.ndarray, reach: np.ndarray
) -> np.ndarray:
    """``(K,)`` the largest s in [0, 1] with ``|free + s (target - free) - hip| <= reach``
    (``free`` is within reach)."""
    d, e = target - free, free - hip
    a = np.maximum(np.sum(d * d, 1), 1e-12)
    b = 2 * np.sum(d * e, 1)
    c = np.sum(e * e, 1) - reach**2
    root = (-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))) / (2 * a)
    return np.clip(root * 0.999, 0.0, 1.0)


def lock_feet(
    sk: Skeleton,
    root_pos: np.ndarray,
    root_rot: np.ndarray,
    local: np.ndarray,
    contact: np.ndarray,
    fps: float,
) -> FootLock:
    """Lock the feet of a pose sequence (local rotation matrices ``(F, R, 3, 3)``) where
    ``contact`` ``(F, 2)`` says they are planted (see the module)."""
    pos, _ = fk_matrices(sk, root_pos, root_rot, local)
    lift = _lift(pos[:, [sk.index(n) for n in FOOT_JOINTS]])
    root_pos = root_pos + lift[:, None] * np.array([0.0, 1.0, 0.0])
    pos = pos + lift[:, None, None] * np.array([0.0, 1.0, 0.0])
    legs = [[sk.index(n) for n in leg] for leg in LEGS]
    planted = contact.copy()
    for f, (_, _, a, t) in enumerate(legs):
        planted[:, f] |= (pos[:, a, 1] < LOW_ANKLE_M) & (pos[:, t, 1] < LOW_TOE_M)
    weights, targets, drop, far = _plan(pos, legs, planted, fps)
    for _ in range(RELEASE_TRIES):  # a leg that would over-stretch lets go (eases back) instead
        if not far.any():
            break
        planted &= ~far
        weights, targets, drop, far = _plan(pos, legs, planted, fps)
    root_pos = root_pos - drop[:, None] * np.array([0.0, 1.0, 0.0])
    pos, world = fk_matrices(sk, root_pos, root_rot, local)
    local = local.copy()
    out = 0
    for (h, k, a, _), w, target in zip(legs, weights, targets, strict=True):
        on = w > 0
        if not on.any():
            continue
        hinge = world[on, k][:, :, 0]
        r_hip, r_knee, far = two_bone(pos[on, h], pos[on, k], pos[on, a], target[on], hinge)
        out += int(far.sum())
        w_hip = r_hip @ world[on, h]
        w_knee = r_knee @ world[on, k]
        parent = world[on, sk.parents[h]]
        local[on, sk.slot[sk.names[h]]] = np.swapaxes(parent, 1, 2) @ w_hip
        local[on, sk.slot[sk.names[k]]] = np.swapaxes(w_hip, 1, 2) @ w_knee
        local[on, sk.slot[sk.names[a]]] = np.swapaxes(w_knee, 1, 2) @ world[on, a]
    final, _ = fk_matrices(sk, root_pos, root_rot, local)
    again = _lift(final[:, [sk.index(n) for n in FOOT_JOINTS]])  # a free foot under dropped hips
    root_pos = root_pos + again[:, None] * np.array([0.0, 1.0, 0.0])
    return FootLock(root_pos, local, np.stack(weights, 1), drop - again, lift + again, out)
