"""The BVH motion-capture format: parsing, forward kinematics, units.

``parse_bvh`` reads the hierarchy (offsets, channels in their listed order, end sites) and the
frames; ``forward_kinematics`` composes each joint's local rotation (Euler angles in the file's
own channel order, intrinsic, degrees) down the tree and returns world positions in metres and
the root's orientation. ``detect_unit_scale`` picks metres per file unit from a list of
candidates by the rest pose's height (CMU's BVH releases use the ASF unit, 1/0.45 inch).
Every malformed file is a :class:`~cc_motiongen.errors.DataError` naming what was expected.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from cc_motiongen.errors import DataError
from cc_motiongen.paths import check_input_file

UNIT_CANDIDATES = {  # metres per file unit
    "m": 1.0,
    "dm": 0.1,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
    "foot": 0.3048,
}
REFERENCE_HEIGHT_M = 1.7
AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class BvhJoint:
    name: str
    parent: int  # -1 for the root
    offset: np.ndarray  # (3,) file units
    channels: tuple[str, ...]  # e.g. ("Xposition", ..., "Zrotation"); empty for end sites
    end_site: bool = False


@dataclass(frozen=True)
class BvhTake:
    joints: tuple[BvhJoint, ...]
    frames: np.ndarray  # (F, total channels), file units and degrees
    frame_time: float  # seconds
    source: str

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        return self.frames.shape[0] * self.frame_time


# ---------------------------------------------------------------- parsing


class _Tokens:
    def __init__(self, text: str, source: str) -> None:
        self.items = text.split()
        self.pos = 0
        self.source = source

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise DataError("BVH file ends early", file=self.source, expected=what, found="EOF")
        self.pos += 1
        return self.items[self.pos - 1]

    def expect(self, word: str) -> None:
        found = self.next(word)
        if found.upper() != word.upper():
            raise DataError("malformed BVH", file=self.source, expected=word, found=found)

    def number(self, what: str) -> float:
        token = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise DataError(
                "BVH number expected", file=self.source, key=what, found=token
            ) from None
        if not np.isfinite(value):
            raise DataError("BVH number is not finite", file=self.source, key=what, found=token)
        return value


def _parse_joint(tok: _Tokens, name: str, parent: int, joints: list[BvhJoint]) -> None:
    tok.expect("{")
    tok.expect("OFFSET")
    offset = np.array([tok.number(f"{name} OFFSET") for _ in range(3)])
    channels: tuple[str, ...] = ()
    index = len(joints)
    if parent >= -1 and name != "End Site":
        tok.expect("CHANNELS")
        count = int(tok.number(f"{name} CHANNELS"))
        channels = tuple(tok.next("channel name") for _ in range(count))
        for ch in channels:
            if not re.fullmatch(r"[XYZ](position|rotation)", ch, flags=re.IGNORECASE):
                raise DataError("unknown BVH channel", file=tok.source, key=name, found=ch)
    joints.append(BvhJoint(name, parent, offset, channels, end_site=name == "End Site"))
    while True:
        word = tok.next("JOINT, End Site or }")
        if word == "}":
            return
        if word.upper() == "JOINT":
            _parse_joint(tok, tok.next("joint name"), index, joints)
        elif word.upper() == "END":
            tok.expect("Site")
            _parse_joint(tok, "End Site", index, joints)
        else:
            raise DataError("malformed BVH hierarchy", file=tok.source, key=name, found=word)


def parse_bvh_text(text: str, source: str = "<text>") -> BvhTake:
    """Parse BVH text: hierarchy, then ``Frames:``, ``Frame Time:`` and the channel values."""
    tok = _Tokens(text, source)
    tok.expect("HIERARCHY")
    tok.expect("ROOT")
    joints: list[BvhJoint] = []
    _parse_joint(tok, tok.next("root name"), -1, joints)
    tok.expect("MOTION")
    tok.expect("Frames:")
    count = int(tok.number("Frames"))
    tok.expect("Frame")
    tok.expect("Time:")
    frame_time = tok.number("Frame Time")
    if frame_time <= 0 or count < 2:
        raise DataError(
            "BVH needs at least 2 frames and a positive frame time",
            file=source,
            found=f"{count} frames, frame time {frame_time}",
        )
    width = sum(len(j.channels) for j in joints)
    values = tok.items[tok.pos :]
    if len(values) != count * width:
        raise DataError(
            "BVH frame data does not match the hierarchy",
            file=source,
            expected=f"{count} frames x {width} channels = {count * width} values",
            found=f"{len(values)} values",
        )
    try:
        frames = np.asarray(values, dtype=np.float64).reshape(count, width)
    except ValueError as exc:
        raise DataError(f"BVH frame data is not numeric: {exc}", file=source) from exc
    if not np.isfinite(frames).all():
        raise DataError("BVH frame data has non-finite values", file=source)
    return BvhTake(tuple(joints), frames, frame_time, source)


def parse_bvh(path: str | Path) -> BvhTake:
    path = check_input_file(path, "BVH file", expected="a .bvh motion-capture file")
    return parse_bvh_text(path.read_text(encoding="utf-8", errors="replace"), str(path))


# ---------------------------------------------------------------- forward kinematics


def _local_transforms(take: BvhTake) -> tuple[list[Rotation | None], list[np.ndarray]]:
    """Per joint: local rotation over frames (None when it has none) and translation (F, 3)."""
    rotations: list[Rotation | None] = []
    translations: list[np.ndarray] = []
    col = 0
    frames = take.frames.shape[0]
    for joint in take.joints:
        trans = np.tile(joint.offset, (frames, 1))
        order, angles = "", []
        for ch in joint.channels:
            axis = ch[0].lower()
            if ch.lower().endswith("position"):
                trans[:, AXES[axis]] += take.frames[:, col]
            else:
                order += axis.upper()  # upper case: intrinsic, in the listed order
                angles.append(take.frames[:, col])
            col += 1
        rot = Rotation.from_euler(order, np.stack(angles, 1), degrees=True) if order else None
        rotations.append(rot)
        translations.append(trans)
    return rotations, translations


def world_transforms(take: BvhTake, scale: float) -> tuple[np.ndarray, list[Rotation]]:
    """World positions ``(F, J, 3)`` in metres (joints and end sites, file order) and each
    joint's world rotation over the frames."""
    rotations, translations = _local_transforms(take)
    frames = take.frames.shape[0]
    world_rot: list[Rotation] = []
    positions = np.zeros((frames, len(take.joints), 3))
    identity = Rotation.identity(frames)
    for j, joint in enumerate(take.joints):
        local = rotations[j] or identity
        if joint.parent < 0:
            positions[:, j] = translations[j]
            world_rot.append(local)
            continue
        parent_rot = world_rot[joint.parent]
        positions[:, j] = positions[:, joint.parent] + parent_rot.apply(translations[j])
        world_rot.append(parent_rot * local)
    return positions * scale, world_rot


def forward_kinematics(take: BvhTake, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``(F, J, 3)`` in metres (joints and end sites, file order) and the
    root's world orientation ``(F, 4)`` (w, x, y, z)."""
    positions, world_rot = world_transforms(take, scale)
    return positions, world_rot[0].as_quat(scalar_first=True)


def rest_pose(take: BvhTake) -> np.ndarray:
    """``(J, 3)`` joint positions with every channel at zero (file units)."""
    still = BvhTake(take.joints, np.zeros((2, take.frames.shape[1])), 1.0, take.source)
    return forward_kinematics(still, 1.0)[0][0]


def detect_unit_scale(take: BvhTake) -> float:
    """Metres per file unit: the candidate making the rest pose closest to a 1.7 m person."""
    rest = rest_pose(take)
    height = float(rest[:, 1].max() - rest[:, 1].min())
    if height <= 0:
        raise DataError("BVH rest pose has no height; pass unit_scale", file=take.source)
    return min(UNIT_CANDIDATES.values(), key=lambda s: abs(np.log(s * height / REFERENCE_HEIGHT_M)))
