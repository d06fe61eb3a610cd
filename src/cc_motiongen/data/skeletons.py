"""Joint maps: which joint of a humanoid BVH plays each joint of the CMU 31-joint skeleton.

The package's one skeleton is CMU's (``assets/cmu_skeleton.bvh``: subject 131's hierarchy in
metres, 31 joints and 7 end sites). A take on another skeleton is read through a map from CMU
names to its own names (``retarget.to_cmu``). CMU joints a map leaves out are held at rest
(``LHipJoint``, the hands' finger and thumb joints, the second neck joint of Mixamo's one-neck
rig). Names are compared after removing a namespace prefix (``mixamorig:Hips`` -> ``Hips``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

from cc_motiongen.data.bvh import BvhTake, parse_bvh_text
from cc_motiongen.errors import DataError

SKELETON_NAME = "cmu_skeleton.bvh"
SKELETONS = ("auto", "cmu", "cc_base", "mixamo")


@dataclass(frozen=True)
class JointMap:
    """CMU joint name -> the source skeleton's joint name; ``unit``: metres per file unit, or
    None to detect it from the rest pose."""

    name: str
    joints: dict[str, str]
    unit: float | None = None


def _sided(pairs: dict[str, str]) -> dict[str, str]:
    """Expand ``{cmu: source}`` written with ``{S}``/``{s}``/``{side}`` for both sides."""
    out: dict[str, str] = {}
    for cmu, src in pairs.items():
        if "{" not in cmu:
            out[cmu] = src
            continue
        for side, s, full in (("Left", "L", "Left"), ("Right", "R", "Right")):
            out[cmu.format(side=side, s=s)] = src.format(side=full, s=s)
    return out


CMU_NAMES = (
    "Hips",
    "LHipJoint",
    "LeftHip",
    "LeftKnee",
    "LeftAnkle",
    "LeftToe",
    "RHipJoint",
    "RightHip",
    "RightKnee",
    "RightAnkle",
    "RightToe",
    "lowerback",
    "Chest",
    "Chest2",
    "lowerneck",
    "Neck",
    "Head",
    "LeftCollar",
    "LeftShoulder",
    "LeftElbow",
    "LeftWrist",
    "lhand",
    "LFingers",
    "LThumb",
    "RightCollar",
    "RightShoulder",
    "RightElbow",
    "RightWrist",
    "rhand",
    "RFingers",
    "RThumb",
)

JOINT_MAPS: dict[str, JointMap] = {
    "cmu": JointMap("cmu", {n: n for n in CMU_NAMES}),
    "cc_base": JointMap(  # Reallusion Character Creator, centimetres
        "cc_base",
        _sided(
            {
                "Hips": "CC_Base_Hip",
                "{side}Hip": "CC_Base_{s}_Thigh",
                "{side}Knee": "CC_Base_{s}_Calf",
                "{side}Ankle": "CC_Base_{s}_Foot",
                "{side}Toe": "CC_Base_{s}_ToeBase",
                "lowerback": "CC_Base_Waist",
                "Chest": "CC_Base_Spine01",
                "Chest2": "CC_Base_Spine02",
                "lowerneck": "CC_Base_NeckTwist01",
                "Neck": "CC_Base_NeckTwist02",
                "Head": "CC_Base_Head",
                "{side}Collar": "CC_Base_{s}_Clavicle",
                "{side}Shoulder": "CC_Base_{s}_Upperarm",
                "{side}Elbow": "CC_Base_{s}_Forearm",
                "{side}Wrist": "CC_Base_{s}_Hand",
            }
        ),
        unit=0.01,
    ),
    "mixamo": JointMap(  # Adobe Mixamo rigs (one neck joint)
        "mixamo",
        _sided(
            {
                "Hips": "Hips",
                "{side}Hip": "{side}UpLeg",
                "{side}Knee": "{side}Leg",
                "{side}Ankle": "{side}Foot",
                "{side}Toe": "{side}ToeBase",
                "lowerback": "Spine",
                "Chest": "Spine1",
                "Chest2": "Spine2",
                "lowerneck": "Neck",
                "Head": "Head",
                "{side}Collar": "{side}Shoulder",
                "{side}Shoulder": "{side}Arm",
                "{side}Elbow": "{side}ForeArm",
                "{side}Wrist": "{side}Hand",
            }
        ),
    ),
}
# the names that identify a skeleton when --skeleton auto
SIGNATURES = {
    "cc_base": ("CC_Base_Hip", "CC_Base_L_Thigh"),
    "mixamo": ("LeftUpLeg", "LeftForeArm"),
    "cmu": ("LeftHip", "lowerback"),
}


def plain_name(name: str) -> str:
    """A joint name without its namespace prefix (``mixamorig:LeftArm`` -> ``LeftArm``)."""
    return re.sub(r"^.*:", "", name)


def joint_index(take: BvhTake) -> dict[str, int]:
    """Plain joint name -> index of the take's joints (end sites left out)."""
    return {plain_name(j.name): i for i, j in enumerate(take.joints) if not j.end_site}


def detect_skeleton(take: BvhTake) -> str:
    """The map whose signature names the take has, or a DataError naming what was looked for."""
    names = joint_index(take)
    for name, signature in SIGNATURES.items():
        if all(s in names for s in signature):
            return name
    raise DataError(
        "cannot tell the BVH's skeleton; pass --skeleton",
        file=take.source,
        expected=" or ".join(f"{k} ({', '.join(v)})" for k, v in SIGNATURES.items()),
        found=", ".join(list(names)[:8]) + (", ..." if len(names) > 8 else ""),
    )


def joint_map(take: BvhTake, skeleton: str) -> JointMap:
    """The map of ``skeleton`` (``auto``: detected), checked against the take: a take missing
    a mapped joint is one error naming every joint missing."""
    if skeleton not in SKELETONS:
        raise DataError("unknown skeleton", key="skeleton", expected=SKELETONS, found=skeleton)
    chosen = JOINT_MAPS[detect_skeleton(take) if skeleton == "auto" else skeleton]
    names = joint_index(take)
    missing = [src for src in chosen.joints.values() if src not in names]
    if missing:
        raise DataError(
            f"the BVH lacks joints of the {chosen.name} joint map",
            file=take.source,
            key="skeleton",
            expected=f"{len(chosen.joints)} mapped joints",
            found=f"{len(missing)} missing: {', '.join(missing)}",
        )
    return chosen


@lru_cache(maxsize=1)
def cmu_skeleton() -> BvhTake:
    """The package's CMU hierarchy (metres, zero rotations) as a two-frame take."""
    ref = resources.files("cc_motiongen") / "assets" / SKELETON_NAME
    try:
        text = ref.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataError(f"the CMU skeleton asset is unreadable: {exc}", file=str(ref)) from exc
    return parse_bvh_text(text, str(ref))
