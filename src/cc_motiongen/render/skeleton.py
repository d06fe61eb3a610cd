"""The CMU skeleton the decoder animates, and forward kinematics in NumPy.

The hierarchy is the package's ``assets/cmu_skeleton.bvh`` (subject 131's, metres, 31 joints and
7 end sites; ``data/skeletons.py``): every take is retargeted onto it and every decoded motion is
written on it, with CMU's names and the Head's end site.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from cc_motiongen.data.skeletons import cmu_skeleton


@dataclass(frozen=True)
class Skeleton:
    """The hierarchy, file order (end sites included): J joints, R = rotating joints but root."""

    names: tuple[str, ...]  # (J,) end sites are "<parent>_end"
    parents: np.ndarray  # (J,) int, -1 for the root
    offsets: np.ndarray  # (J, 3) metres
    orders: tuple[str, ...]  # (J,) Euler order of the rotation channels ("" for end sites)
    end_site: np.ndarray  # (J,) bool

    @cached_property
    def rotating(self) -> np.ndarray:
        """``(R,)`` indices of the joints with rotation channels, root excluded."""
        return np.flatnonzero(~self.end_site)[1:]

    @cached_property
    def slot(self) -> dict[str, int]:
        """Joint name -> its index among the rotating joints (``local[:, slot]``)."""
        return {self.names[j]: i for i, j in enumerate(self.rotating)}

    def index(self, name: str) -> int:
        return self.names.index(name)

    @cached_property
    def lower(self) -> np.ndarray:
        """``(J,)`` the encoder's support joints: below the root by half its rest height."""
        rest = self.rest()
        return rest[:, 1] < rest[0, 1] - 0.5 * (rest[0, 1] - rest[:, 1].min())

    def rest(self) -> np.ndarray:
        """``(J, 3)`` joint positions at zero rotation, root at the origin."""
        pos = np.zeros((len(self.names), 3))
        for j in range(1, len(self.names)):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos


@lru_cache(maxsize=1)
def cmu() -> Skeleton:
    """The package's CMU skeleton."""
    take = cmu_skeleton()
    names = [f"{take.joints[j.parent].name}_end" if j.end_site else j.name for j in take.joints]
    orders = tuple(
        "".join(c[0].upper() for c in j.channels if c.lower().endswith("rotation"))
        for j in take.joints
    )
    return Skeleton(
        names=tuple(names),
        parents=np.array([j.parent for j in take.joints]),
        offsets=np.stack([j.offset for j in take.joints]),
        orders=orders,
        end_site=np.array([j.end_site for j in take.joints]),
    )


def rotvec_matrix(r: np.ndarray) -> np.ndarray:
    """Rodrigues: ``(..., 3)`` rotation vectors -> ``(..., 3, 3)`` matrices."""
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    k = r / np.maximum(theta, 1e-12)
    zero = np.zeros_like(k[..., 0])
    skew = np.stack(
        [zero, -k[..., 2], k[..., 1], k[..., 2], zero, -k[..., 0], -k[..., 1], k[..., 0], zero],
        axis=-1,
    ).reshape(*r.shape[:-1], 3, 3)
    s, c = np.sin(theta)[..., None], np.cos(theta)[..., None]
    return np.eye(3) + s * skew + (1 - c) * (skew @ skew)


def world_matrices(sk: Skeleton, root_rot: np.ndarray, local: np.ndarray) -> np.ndarray:
    """``(F, J, 3, 3)`` world rotations from the root's ``(F, 3, 3)`` and local ``(F, R, 3, 3)``
    (end sites take their parent's)."""
    frames = root_rot.shape[0]
    world = np.empty((frames, len(sk.names), 3, 3))
    world[:, 0] = root_rot
    slot = {int(j): i for i, j in enumerate(sk.rotating)}
    for j in range(1, len(sk.names)):
        p = int(sk.parents[j])
        world[:, j] = world[:, p] @ local[:, slot[j]] if j in slot else world[:, p]
    return world


def fk_matrices(
    sk: Skeleton, root_pos: np.ndarray, root_rot: np.ndarray, local: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``(F, J, 3)`` and rotations ``(F, J, 3, 3)`` from the root ``(F, 3)``,
    ``(F, 3, 3)`` and local rotation matrices ``(F, R, 3, 3)``."""
    world = world_matrices(sk, root_rot, local)
    pos = np.empty((root_pos.shape[0], len(sk.names), 3))
    pos[:, 0] = root_pos
    for j in range(1, len(sk.names)):
        p = int(sk.parents[j])
        pos[:, j] = pos[:, p] + world[:, p] @ sk.offsets[j]
    return pos, world


def fk_numpy(
    sk: Skeleton, root_pos: np.ndarray, root_rot: np.ndarray, local: np.ndarray
) -> np.ndarray:
    """World positions ``(F, J, 3)`` from the root ``(F, 3)``, ``(F, 3, 3)`` and the local
    rotation vectors ``(F, R, 3)`` of the rotating joints."""
    return fk_matrices(sk, root_pos, root_rot, rotvec_matrix(local))[0]
