"""The CMU skeleton and its pose prior (``assets/pose_prior.npz``), and forward kinematics.

The asset holds the hierarchy of the CMU subject-131 takes (names, parents, offsets in metres,
each joint's Euler channel order, end-site flags) and the prior: every frame of the three takes
at 30 fps as local joint rotations (rotation vectors, ``(N, R, 3)``, R rotating joints but the
root) with the frame's tension and support distance (the encoder's definitions, root at rest).
It is built once by ``scripts/build_pose_prior.py``; an installed package needs nothing else.

Credit (the asset's data): "The data used in this project was obtained from mocap.cs.cmu.edu.
The database was created with funding from NSF EIA-0196217." (subject 131, via B. Hahne's BVH
release and github.com/yuki-koyama/bvh11; see ``assets/pose_prior.CREDIT.txt``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from cc_motiongen.data.mocap import STABILITY_SCALE_M, SUPPORT_BAND_M
from cc_motiongen.errors import DataError

PRIOR_NAME = "pose_prior.npz"


@dataclass(frozen=True)
class Skeleton:
    """The hierarchy, file order (end sites included): J joints, R = rotating joints but root."""

    names: tuple[str, ...]  # (J,) end sites are "<parent>_end"
    parents: np.ndarray  # (J,) int, -1 for the root
    offsets: np.ndarray  # (J, 3) metres
    orders: tuple[str, ...]  # (J,) Euler order of the rotation channels ("" for end sites)
    end_site: np.ndarray  # (J,) bool

    @property
    def rotating(self) -> np.ndarray:
        """``(R,)`` indices of the joints with rotation channels, root excluded."""
        return np.flatnonzero(~self.end_site)[1:]

    @property
    def chain(self) -> np.ndarray:
        """``(J,)`` bone-chain length from the root, metres."""
        lengths = np.zeros(len(self.names))
        for j in range(1, len(self.names)):
            lengths[j] = lengths[self.parents[j]] + np.linalg.norm(self.offsets[j])
        return lengths

    @property
    def lower(self) -> np.ndarray:
        """``(J,)`` the encoder's support joints: below the root by half its rest height."""
        rest = fk_numpy(
            self, np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, self.rotating.size, 3))
        )[0]
        return rest[:, 1] < rest[0, 1] - 0.5 * (rest[0, 1] - rest[:, 1].min())


@dataclass(frozen=True)
class PosePrior:
    skeleton: Skeleton
    poses: np.ndarray  # (N, R, 3) local rotation vectors, radians
    tension: np.ndarray  # (N,)
    support: np.ndarray  # (N,) horizontal distance mean joint -> support, metres
    hip_height: float  # metres, root above the lowest foot, median over the prior
    low: np.ndarray  # (R, 3) per-axis rotation-vector bounds of the prior (joint limits)
    high: np.ndarray  # (R, 3)


def save_prior(prior: PosePrior) -> bytes:
    """The asset's bytes (a compressed npz, no pickle)."""
    import io

    sk = prior.skeleton
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        names=np.array(sk.names),
        parents=sk.parents.astype(np.int64),
        offsets=sk.offsets.astype(np.float64),
        orders=np.array(sk.orders),
        end_site=sk.end_site,
        poses=prior.poses.astype(np.float32),
        tension=prior.tension.astype(np.float32),
        support=prior.support.astype(np.float32),
        hip_height=np.float64(prior.hip_height),
        low=prior.low.astype(np.float32),
        high=prior.high.astype(np.float32),
    )
    return buffer.getvalue()


def read_prior(path: str | Path) -> PosePrior:
    """Read a prior written by :func:`save_prior`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            sk = Skeleton(
                names=tuple(str(n) for n in z["names"]),
                parents=z["parents"],
                offsets=z["offsets"],
                orders=tuple(str(o) for o in z["orders"]),
                end_site=z["end_site"].astype(bool),
            )
            return PosePrior(
                sk,
                z["poses"].astype(np.float64),
                z["tension"].astype(np.float64),
                z["support"].astype(np.float64),
                float(z["hip_height"]),
                z["low"].astype(np.float64),
                z["high"].astype(np.float64),
            )
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"pose prior unreadable: {exc}", file=path) from exc


@lru_cache(maxsize=1)
def load_prior() -> PosePrior:
    """The shipped prior (``cc_motiongen/assets/pose_prior.npz``)."""
    ref = resources.files("cc_motiongen") / "assets" / PRIOR_NAME
    with resources.as_file(ref) as path:
        return read_prior(path)


# ---------------------------------------------------------------- forward kinematics


def rotvec_matrix(r: torch.Tensor) -> torch.Tensor:
    """Rodrigues: ``(..., 3)`` rotation vectors -> ``(..., 3, 3)`` matrices (differentiable)."""
    theta = torch.sqrt((r * r).sum(-1, keepdim=True) + 1e-12)
    k = r / theta
    zero = torch.zeros_like(k[..., 0])
    skew = torch.stack(
        [zero, -k[..., 2], k[..., 1], k[..., 2], zero, -k[..., 0], -k[..., 1], k[..., 0], zero],
        dim=-1,
    ).reshape(*r.shape[:-1], 3, 3)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    eye = torch.eye(3, dtype=r.dtype).expand_as(skew)
    return eye + s * skew + (1 - c) * (skew @ skew)


def fk_torch(
    sk: Skeleton, root_pos: torch.Tensor, root_rot: torch.Tensor, local: torch.Tensor
) -> torch.Tensor:
    """World positions ``(F, J, 3)`` from the root ``(F, 3)``, ``(F, 3, 3)`` and the local
    rotation vectors ``(F, R, 3)`` of the rotating joints."""
    mats = rotvec_matrix(local)
    slot = {int(j): i for i, j in enumerate(sk.rotating)}
    offsets = torch.as_tensor(sk.offsets, dtype=root_pos.dtype)
    world: list[torch.Tensor] = [root_rot]
    pos: list[torch.Tensor] = [root_pos]
    for j in range(1, len(sk.names)):
        p = int(sk.parents[j])
        pos.append(pos[p] + world[p] @ offsets[j])
        world.append(world[p] @ mats[:, slot[j]] if j in slot else world[p])
    return torch.stack(pos, dim=1)


def fk_numpy(
    sk: Skeleton, root_pos: np.ndarray, root_rot: np.ndarray, local: np.ndarray
) -> np.ndarray:
    """:func:`fk_torch` on NumPy arrays (float64)."""
    with torch.no_grad():
        out = fk_torch(
            sk,
            torch.as_tensor(root_pos, dtype=torch.float64),
            torch.as_tensor(root_rot, dtype=torch.float64),
            torch.as_tensor(local, dtype=torch.float64),
        )
    return out.numpy()


def support_distance(joints: torch.Tensor, lower: np.ndarray) -> torch.Tensor:
    """``(F,)`` the encoder's d: horizontal distance of the mean joint from the support."""
    com = joints.mean(dim=1)
    feet = joints[:, torch.as_tensor(lower)]
    height = feet[..., 1] - feet[..., 1].min(dim=1, keepdim=True).values
    weight = torch.exp(-height / SUPPORT_BAND_M)
    support = (feet * weight[..., None]).sum(1) / weight.sum(1, keepdim=True)
    diff = (com - support)[:, [0, 2]]
    return torch.sqrt((diff * diff).sum(-1) + 1e-10)


def stability_of(d: torch.Tensor) -> torch.Tensor:
    return 1.0 / (1.0 + (d / STABILITY_SCALE_M) ** 2)


def tension_of(sk: Skeleton, joints: torch.Tensor) -> torch.Tensor:
    """``(F,)`` the encoder's tension: mean over end sites of reach / chain length, in [0, 1]."""
    end = torch.as_tensor(sk.end_site)
    chain = torch.as_tensor(sk.chain, dtype=joints.dtype)[end]
    reach = torch.sqrt(((joints[:, end] - joints[:, :1]) ** 2).sum(-1) + 1e-12)
    return torch.clamp(reach / chain, 0.0, 1.0).mean(dim=1)
