"""Build ``src/cc_motiongen/assets/pose_prior.npz`` from the CMU takes, once.

    PYTHONPATH=src python scripts/build_pose_prior.py [--mocap ../shared/data/mocap]

Every take is parsed with the package's own BVH reader, brought to metres by its detected unit,
resampled to 30 fps (every 4th frame of 120), and each frame's local joint rotations are stored
as rotation vectors with the frame's tension and support distance (the encoder's definitions).
The joint limits are each rotation-vector axis's range over the prior, widened by LIMIT_MARGIN.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from cc_motiongen.atomic import write_atomic
from cc_motiongen.data.bvh import BvhTake, detect_unit_scale, parse_bvh
from cc_motiongen.render.skeleton import (
    PosePrior,
    Skeleton,
    fk_numpy,
    save_prior,
    support_distance,
    tension_of,
)

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "src" / "cc_motiongen" / "assets" / "pose_prior.npz"
CREDIT = OUT.with_name("pose_prior.CREDIT.txt")
STEP = 4  # 120 fps -> 30 fps
LIMIT_MARGIN = np.deg2rad(25.0)
CREDIT_TEXT = (
    "pose_prior.npz: local joint rotations of CMU Graphics Lab Motion Capture Database subject\n"
    "131 (takes 131_01, 131_02, 131_03; B. Hahne's BVH release via github.com/yuki-koyama/bvh11),\n"
    "built by scripts/build_pose_prior.py.\n"
    "The data used in this project was obtained from mocap.cs.cmu.edu.\n"
    "The database was created with funding from NSF EIA-0196217.\n"
)


def skeleton_of(take: BvhTake, scale: float) -> Skeleton:
    names = []
    for j in take.joints:
        names.append(f"{take.joints[j.parent].name}_end" if j.end_site else j.name)
    orders = tuple(
        "".join(c[0].upper() for c in j.channels if c.lower().endswith("rotation"))
        for j in take.joints
    )
    return Skeleton(
        names=tuple(names),
        parents=np.array([j.parent for j in take.joints]),
        offsets=np.stack([j.offset for j in take.joints]) * scale,
        orders=orders,
        end_site=np.array([j.end_site for j in take.joints]),
    )


def local_rotations(take: BvhTake, sk: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Root position (F, 3) file units, root rotation (F, 3, 3), local rotvecs (F, R, 3)."""
    col, rots, root_pos = 0, [], np.zeros((take.frames.shape[0], 3))
    for j, joint in zip(range(len(take.joints)), take.joints, strict=True):
        angles = []
        for ch in joint.channels:
            if ch.lower().endswith("position"):
                root_pos[:, "xyz".index(ch[0].lower())] = take.frames[:, col]
            else:
                angles.append(take.frames[:, col])
            col += 1
        if sk.orders[j]:
            rots.append(Rotation.from_euler(sk.orders[j], np.stack(angles, 1), degrees=True))
    local = np.stack([r.as_rotvec() for r in rots[1:]], axis=1)
    return root_pos, rots[0].as_matrix(), local


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--mocap", type=Path, default=ROOT.parent.parent / "shared" / "data" / "mocap"
    )
    args = parser.parse_args()
    files = sorted(args.mocap.glob("*.bvh"))
    if not files:
        raise SystemExit(f"no .bvh files in {args.mocap}")
    poses, tension, support, hips = [], [], [], []
    sk = None
    for path in files:
        take = parse_bvh(path)
        scale = detect_unit_scale(take)
        sk = skeleton_of(take, scale)
        root_pos, root_rot, local = local_rotations(take, sk)
        root_pos, root_rot, local = root_pos[::STEP] * scale, root_rot[::STEP], local[::STEP]
        joints = fk_numpy(sk, root_pos, root_rot, local)
        tj = torch.as_tensor(joints)
        poses.append(local)
        tension.append(tension_of(sk, tj).numpy())
        support.append(support_distance(tj, sk.lower).numpy())
        hips.append(joints[:, 0, 1] - joints[:, sk.lower, 1].min(axis=1))
        print(f"{path.name}: {local.shape[0]} frames, unit {scale:.5f} m")
    assert sk is not None
    all_poses = np.concatenate(poses)
    prior = PosePrior(
        skeleton=sk,
        poses=all_poses,
        tension=np.concatenate(tension),
        support=np.concatenate(support),
        hip_height=float(np.median(np.concatenate(hips))),
        low=all_poses.min(axis=0) - LIMIT_MARGIN,
        high=all_poses.max(axis=0) + LIMIT_MARGIN,
    )
    data = save_prior(prior)
    write_atomic(OUT, data)
    write_atomic(CREDIT, CREDIT_TEXT.encode("utf-8"))
    print(
        f"wrote {OUT} ({len(data) / 1024:.0f} KiB, {all_poses.shape[0]} poses, "
        f"tension {prior.tension.min():.3f}..{prior.tension.max():.3f}, "
        f"hip height {prior.hip_height:.3f} m)"
    )


if __name__ == "__main__":
    main()
