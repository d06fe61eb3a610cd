"""Any humanoid BVH onto the CMU 31-joint skeleton: world-rotation retargeting, and mirroring.

``to_cmu(take, skeleton)`` reads a take through its joint map (``data/skeletons.py``) and gives
a take on the package's CMU hierarchy (metres, CMU names, each joint's own Euler order, the
Head's end site kept), which the encoder and the exporters read as any CMU take:

* every mapped CMU joint j takes its source joint's **world rotation** times a constant
  calibration ``C_j``: ``W_cmu(j, t) = W_src(j, t) C_j``, so the source's twist (forearm, head,
  foot) survives frame by frame, and the bone to j's next mapped joint points exactly as the
  source's does. ``C_j`` is fixed at one calibration frame for all joints, the one closest to
  the CMU rest pose after turning the body to the CMU rest facing (the twist reference): there
  each CMU joint is the smallest swing from rest onto the source bone, so relative twists agree;
  a joint whose bone ends at an end site or an unmapped joint (head, wrists, toes) has no bone
  to point: its calibration puts it, on average over the take, at CMU's rest on its parent (the
  head on average upright on the neck, the hand along the forearm, the toes in line with the
  foot), and it turns from there as the source's does. The root aligns two vectors
  (up the spine, and from the right hip to the left one);
* CMU joints without a counterpart (``LHipJoint``, fingers, thumbs) are held at rest;
* the root's path is scaled by the ratio of leg lengths (hip to ankle, CMU / source).

``mirror_cmu(take)`` reflects a CMU take left-right (x -> -x, left and right joints swapped):
a second, equally valid performance over the (nearly) symmetric skeleton.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from cc_motiongen.data.bvh import BvhJoint, BvhTake, detect_unit_scale, world_transforms
from cc_motiongen.data.skeletons import JointMap, cmu_skeleton, joint_index, joint_map

# where a CMU joint with several children points its bone (the others follow from offsets)
PRIMARY_CHILD = {"Hips": "lowerback", "Chest2": "lowerneck"}
LEG = ("LeftHip", "LeftKnee", "LeftAnkle")
MIN_BONE_M = 0.01  # a CMU joint points at a joint at least this far away
MIRROR = np.diag([-1.0, 1.0, 1.0])


def to_cmu(
    take: BvhTake, skeleton: str = "auto", unit_scale: float | None = None
) -> tuple[BvhTake, float | None]:
    """The take on the CMU skeleton and the unit scale to read it with: a CMU take that has
    the package's hierarchy comes back as it is (its own units), any other is retargeted
    (metres, scale 1.0)."""
    jmap = joint_map(take, skeleton)
    if jmap.name == "cmu" and _same_hierarchy(take, cmu_skeleton()):
        return take, unit_scale
    scale = unit_scale or jmap.unit or detect_unit_scale(take)
    return retarget(take, jmap, scale), 1.0


def _same_hierarchy(take: BvhTake, target: BvhTake) -> bool:
    ours = [(j.name, j.parent, j.end_site) for j in take.joints]
    return ours == [(j.name, j.parent, j.end_site) for j in target.joints]


# ---------------------------------------------------------------- retargeting


def retarget(take: BvhTake, jmap: JointMap, scale: float) -> BvhTake:
    """``take`` (metres per unit ``scale``) onto the CMU skeleton through ``jmap``."""
    target = cmu_skeleton()
    src_pos, src_rot = world_transforms(take, scale)
    index = joint_index(take)
    src = {cmu: index[name] for cmu, name in jmap.joints.items()}
    rest = _rest_positions(target)
    facing = _facing(src_pos, src, rest, target)
    bones = {
        j: _bone_paths(target, j, src, src_pos, rest)
        for j, joint in enumerate(target.joints)
        if joint.name in src and not joint.end_site
    }
    k = _calibration_frame({j: b for j, b in bones.items() if b is not None}, facing, target)
    world: list[Rotation] = []
    for j, joint in enumerate(target.joints):
        if j in bones:
            s = src[joint.name]
            path = bones[j]
            if path is None:  # a leaf of the map: on average at rest on its parent
                calib = (world[joint.parent].inv() * src_rot[s]).mean().inv()
            else:
                want = _calibrated(target, j, path, src, src_pos, rest, facing, k)
                calib = src_rot[s][k].inv() * want
            world.append(src_rot[s] * calib)
        else:
            world.append(world[joint.parent])  # end sites, and joints held at rest
    ratio = _leg_length(rest, target, {n: i for i, n in _names(target)}) / _leg_length(
        src_pos[0], take, src
    )
    root = src_pos[:, src["Hips"]] * ratio
    return _cmu_take(target, root, world, take)


def _names(take: BvhTake) -> list[tuple[int, str]]:
    return [(i, j.name) for i, j in enumerate(take.joints) if not j.end_site]


def _rest_positions(take: BvhTake) -> np.ndarray:
    """``(J, 3)`` zero-rotation positions of a hierarchy (its own units)."""
    pos = np.zeros((len(take.joints), 3))
    for j, joint in enumerate(take.joints):
        if joint.parent >= 0:
            pos[j] = pos[joint.parent] + joint.offset
    return pos


def _leg_length(pos: np.ndarray, take: BvhTake, index: dict[str, int]) -> float:
    """Hip -> knee -> ankle bone length (from any one frame's positions)."""
    a, b, c = (pos[index[n]] for n in LEG)
    return float(np.linalg.norm(b - a) + np.linalg.norm(c - b))


def _facing(
    src_pos: np.ndarray, src: dict[str, int], rest: np.ndarray, target: BvhTake
) -> Rotation:
    """``(F,)`` the yaw turning the CMU rest facing onto the source's (from the hips)."""
    names = {n: i for i, n in _names(target)}
    want = rest[names["LeftHip"]] - rest[names["RightHip"]]
    got = src_pos[:, src["LeftHip"]] - src_pos[:, src["RightHip"]]
    yaw = np.arctan2(-got[:, 2], got[:, 0]) - np.arctan2(-want[2], want[0])
    return Rotation.from_rotvec(yaw[:, None] * np.array([0.0, 1.0, 0.0]))


def _primary_child(target: BvhTake, j: int) -> int:
    """The child a CMU joint's bone points at (its only child, or ``PRIMARY_CHILD``)."""
    children = [c for c, joint in enumerate(target.joints) if joint.parent == j]
    name = target.joints[j].name
    if name in PRIMARY_CHILD:
        children = [c for c in children if target.joints[c].name == PRIMARY_CHILD[name]]
    return children[0]


def _bone_paths(
    target: BvhTake,
    j: int,
    src: dict[str, int],
    src_pos: np.ndarray,
    rest: np.ndarray,
) -> tuple[np.ndarray, np.ndarray] | None:
    """CMU joint j's rest bone ``(3,)`` and the source's bone over the frames ``(F, 3)``; None
    for a leaf of the map (its bone ends at an end site or at a joint the map leaves out)."""
    child = _mapped_descendant(target, j, src, rest)
    if target.joints[child].name not in src or target.joints[child].end_site:
        return None
    bone = src_pos[:, src[target.joints[child].name]] - src_pos[:, src[target.joints[j].name]]
    return rest[child] - rest[j], bone


def _calibration_frame(
    bones: dict[int, tuple[np.ndarray, np.ndarray]], facing: Rotation, target: BvhTake
) -> int:
    """The frame whose pose, turned to the CMU rest facing, is closest to the CMU rest pose
    (mean cosine of the bones): the one frame every joint is calibrated at."""
    total = np.zeros(len(facing))
    for j, (d_rest, bone) in bones.items():
        if target.joints[j].parent < 0:
            continue
        local = facing.inv().apply(bone)
        total += local @ d_rest / (np.linalg.norm(local, axis=1) * np.linalg.norm(d_rest) + 1e-12)
    return int(np.argmax(total))


def _calibrated(
    target: BvhTake,
    j: int,
    bone: tuple[np.ndarray, np.ndarray],
    src: dict[str, int],
    src_pos: np.ndarray,
    rest: np.ndarray,
    facing: Rotation,
    k: int,
) -> Rotation:
    """The CMU joint's world rotation at the calibration frame k: the smallest swing from its
    rest (turned to the body's facing) onto the source bone; the root aligns the spine and the
    hip-to-hip line."""
    d_rest, path = bone
    if target.joints[j].parent < 0:
        names = {n: i for i, n in _names(target)}
        side_rest = rest[names["LeftHip"]] - rest[names["RightHip"]]
        side = src_pos[k, src["LeftHip"]] - src_pos[k, src["RightHip"]]
        return Rotation.from_matrix(_frame(path[k], side) @ _frame(d_rest, side_rest).T)
    return facing[k] * _swing(d_rest, facing[k].inv().apply(path[k]))


def _mapped_descendant(target: BvhTake, j: int, src: dict[str, int], rest: np.ndarray) -> int:
    """The joint j's bone points at: down its primary chain, the first joint the map places
    (or an end site, or an unmapped branching joint) at least ``MIN_BONE_M`` away."""
    child = _primary_child(target, j)
    while True:
        joint = target.joints[child]
        far = np.linalg.norm(rest[child] - rest[j]) > MIN_BONE_M
        if joint.end_site or (far and joint.name in src):
            return child
        grand = [c for c, g in enumerate(target.joints) if g.parent == child]
        if far and len(grand) != 1:
            return child
        child = _primary_child(target, child)


def _frame(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """``(3, 3)`` orthonormal columns: primary, secondary made orthogonal, their cross."""
    e1 = primary / np.linalg.norm(primary)
    e3 = np.cross(e1, secondary)
    e3 /= np.linalg.norm(e3)
    return np.stack([e1, np.cross(e3, e1), e3], axis=1)


def _swing(a: np.ndarray, b: np.ndarray) -> Rotation:
    """The smallest rotation taking direction a onto direction b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis), float(a @ b)
    if sin < 1e-9:
        return Rotation.identity()
    return Rotation.from_rotvec(axis / sin * np.arctan2(sin, cos))


def _cmu_take(target: BvhTake, root: np.ndarray, world: list[Rotation], src: BvhTake) -> BvhTake:
    """The CMU take with these world rotations: local Euler angles in each joint's order."""
    cols: list[np.ndarray] = []
    for j, joint in enumerate(target.joints):
        if joint.end_site:
            continue
        local = world[j] if joint.parent < 0 else world[joint.parent].inv() * world[j]
        cols.extend(_channels(joint, local, root if joint.parent < 0 else None))
    return BvhTake(target.joints, np.stack(cols, axis=1), src.frame_time, src.source)


def _channels(joint: BvhJoint, local: Rotation, position: np.ndarray | None) -> list[np.ndarray]:
    order = "".join(c[0].upper() for c in joint.channels if c.lower().endswith("rotation"))
    angles = local.as_euler(order, degrees=True)
    out, k = [], 0
    for ch in joint.channels:
        if ch.lower().endswith("position"):
            assert position is not None
            out.append(
                position[:, "xyz".index(ch[0].lower())] - joint.offset["xyz".index(ch[0].lower())]
            )
        else:
            out.append(angles[:, k])
            k += 1
    return out


# ---------------------------------------------------------------- mirroring


def mirror_name(name: str) -> str:
    """The CMU joint on the other side (``LeftHip`` <-> ``RightHip``, ``lhand`` <-> ``rhand``)."""
    for a, b in (("Left", "Right"), ("LHip", "RHip"), ("LF", "RF"), ("LT", "RT"), ("lh", "rh")):
        if name.startswith(a):
            return b + name[len(a) :]
        if name.startswith(b):
            return a + name[len(b) :]
    return name


def mirror_cmu(take: BvhTake, suffix: str = "#mirror") -> BvhTake:
    """A CMU-hierarchy take reflected left-right: positions x -> -x, each joint's local rotation
    conjugated by the reflection (rotation vector (x, y, z) -> (x, -y, -z)) and swapped with its
    other-side joint."""
    names = [j.name for j in take.joints]
    cols = _split_channels(take)
    out: list[np.ndarray] = []
    for joint in take.joints:
        if joint.end_site:
            continue
        other = names.index(mirror_name(joint.name))
        order, angles, position = cols[other]
        rotvec = Rotation.from_euler(order, angles, degrees=True).as_rotvec() * [1.0, -1.0, -1.0]
        local = Rotation.from_rotvec(rotvec)
        if position is not None:
            position = (position + take.joints[other].offset) @ MIRROR
        out.extend(_channels(joint, local, position))
    return replace(take, frames=np.stack(out, axis=1), source=take.source + suffix)


def _split_channels(take: BvhTake) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
    """Per joint: its Euler order, angles ``(F, 3)`` and root translation ``(F, 3)`` or None."""
    out: list[tuple[str, np.ndarray, np.ndarray | None]] = []
    col = 0
    for joint in take.joints:
        order, angles, pos = "", [], np.zeros((take.frames.shape[0], 3))
        has_pos = False
        for ch in joint.channels:
            if ch.lower().endswith("position"):
                pos[:, "xyz".index(ch[0].lower())] = take.frames[:, col]
                has_pos = True
            else:
                order += ch[0].upper()
                angles.append(take.frames[:, col])
            col += 1
        stacked = np.stack(angles, 1) if angles else np.zeros((take.frames.shape[0], 0))
        out.append((order, stacked, pos if has_pos else None))
    return out
