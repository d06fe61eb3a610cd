"""BVH export of a decoded skeleton: standard HIERARCHY/MOTION text.

The hierarchy is the CMU one the decoder solves on (31 joints, 7 end sites, offsets in metres),
channels as CMU's: the root ``Xposition Yposition Zposition Zrotation Yrotation Xrotation``, the
others their own Euler order (ZYX, the arms ZXY), intrinsic, degrees. ``encode-bvh`` and
Blender's importer read it as it is. Written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cc_motiongen.atomic import write_atomic
from cc_motiongen.render.decode import DecodedMotion
from cc_motiongen.render.skeleton import Skeleton

AXIS_NAMES = {"X": "Xrotation", "Y": "Yrotation", "Z": "Zrotation"}


def _hierarchy(sk: Skeleton) -> list[str]:
    lines = ["HIERARCHY"]
    children: dict[int, list[int]] = {j: [] for j in range(len(sk.names))}
    for j in range(1, len(sk.names)):
        children[int(sk.parents[j])].append(j)

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        off = " ".join(f"{v:.6f}" for v in sk.offsets[j])
        if sk.end_site[j]:
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {off}", f"{pad}}}"])
            return
        head = "ROOT" if j == 0 else "JOINT"
        lines.extend([f"{pad}{head} {sk.names[j]}", f"{pad}{{", f"{pad}\tOFFSET {off}"])
        rot = " ".join(AXIS_NAMES[a] for a in sk.orders[j])
        chans = f"6 Xposition Yposition Zposition {rot}" if j == 0 else f"3 {rot}"
        lines.append(f"{pad}\tCHANNELS {chans}")
        for child in children[j]:
            emit(child, depth + 1)
        lines.append(f"{pad}}}")

    emit(0, 0)
    return lines


def channel_values(motion: DecodedMotion) -> np.ndarray:
    """``(F, 6 + 3 R)`` the MOTION values: root position (m), then Euler angles (degrees)."""
    sk = motion.skeleton
    cols = [motion.root_position]
    root = Rotation.from_quat(motion.root_quaternion, scalar_first=True)
    cols.append(root.as_euler(sk.orders[0], degrees=True))
    for slot, j in enumerate(sk.rotating):
        rot = Rotation.from_rotvec(motion.local[:, slot])
        cols.append(rot.as_euler(sk.orders[j], degrees=True))
    return np.concatenate(cols, axis=1)


def bvh_text(motion: DecodedMotion, fps: float | None = None) -> str:
    """The BVH file of ``motion`` (resampled to ``fps`` when given and different)."""
    from cc_motiongen.render.timing import resample_motion

    motion = resample_motion(motion, fps) if fps is not None else motion
    values = channel_values(motion)
    lines = _hierarchy(motion.skeleton)
    lines += ["MOTION", f"Frames: {motion.frames}", f"Frame Time: {1.0 / motion.fps!r}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in values]
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, motion: DecodedMotion, fps: float | None = None) -> Path:
    """Write ``motion`` as a BVH file, atomically; returns the path."""
    path = Path(path)
    write_atomic(path, bvh_text(motion, fps).encode("ascii"))
    return path
