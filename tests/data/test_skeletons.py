"""Joint maps and retargeting: CMU, CC_Base (the dance takes) and Mixamo takes onto CMU's
skeleton, a take missing mapped joints, the mirror, and one take of each skeleton encoded."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cc_motiongen.config import AudioConfig
from cc_motiongen.data.bvh import (
    BvhTake,
    detect_unit_scale,
    forward_kinematics,
    parse_bvh,
    parse_bvh_text,
    world_transforms,
)
from cc_motiongen.data.mocap import encode_take
from cc_motiongen.data.retarget import mirror_cmu, to_cmu
from cc_motiongen.data.skeletons import JOINT_MAPS, detect_skeleton, joint_map
from cc_motiongen.errors import DataError
from real_data import shared_data

# CMU bones whose child is the source joint's direct child in CC_Base (the directions retargeting
# must keep exactly)
CC_BONES = [
    ("LeftHip", "LeftKnee"),
    ("LeftKnee", "LeftAnkle"),
    ("RightAnkle", "RightToe"),
    ("Chest", "Chest2"),
    ("Neck", "Head"),
    ("LeftShoulder", "LeftElbow"),
    ("LeftElbow", "LeftWrist"),
    ("RightShoulder", "RightElbow"),
]


def dance_take(name: str = "cmu_05_03.bvh") -> BvhTake:
    return parse_bvh(shared_data("mocap-dance") / name)


def mixamo_text(cmu_file: Path) -> str:
    """A CMU take with its joints renamed to Mixamo's (``mixamorig:`` prefix); the CMU joints
    Mixamo has no name for keep theirs (the second neck joint becomes ``Neck1``)."""
    names = {cmu: f"mixamorig:{mx}" for cmu, mx in JOINT_MAPS["mixamo"].joints.items()}
    names["Neck"] = "mixamorig:Neck1"
    return re.sub(
        r"(ROOT|JOINT) (\S+)",
        lambda m: f"{m.group(1)} {names.get(m.group(2), m.group(2))}",
        cmu_file.read_text(),
    )


def index(take: BvhTake) -> dict[str, int]:
    return {j.name: i for i, j in enumerate(take.joints) if not j.end_site}


def test_auto_recognises_each_skeleton_by_its_names() -> None:
    cmu = parse_bvh(shared_data("mocap") / "131_01.bvh")
    assert detect_skeleton(cmu) == "cmu"
    assert detect_skeleton(dance_take()) == "cc_base"
    mixamo = parse_bvh_text(mixamo_text(shared_data("mocap") / "131_01.bvh"), "mx.bvh")
    assert detect_skeleton(mixamo) == "mixamo"
    assert joint_map(mixamo, "auto").name == "mixamo"
    stranger = parse_bvh_text(
        mixamo_text(shared_data("mocap") / "131_01.bvh")
        .replace("mixamorig:Left", "mixamorig:Port")
        .replace("LeftHip", "PortHip"),
        "odd.bvh",
    )
    with pytest.raises(DataError, match="cannot tell the BVH's skeleton"):
        detect_skeleton(stranger)


def test_a_take_missing_mapped_joints_is_one_error_naming_them(tmp_path: Path) -> None:
    text = (shared_data("mocap-dance") / "cmu_05_03.bvh").read_text()
    text = text.replace("JOINT CC_Base_L_Calf", "JOINT Knee_L").replace(
        "JOINT CC_Base_Head", "JOINT HeadBone"
    )
    take = parse_bvh_text(text, "broken.bvh")
    with pytest.raises(DataError) as info:
        to_cmu(take, "cc_base")
    message = str(info.value)
    assert "broken.bvh" in message and "2 missing" in message
    assert "CC_Base_L_Calf" in message and "CC_Base_Head" in message
    with pytest.raises(DataError, match="unknown skeleton"):
        to_cmu(take, "daz")


def test_a_cmu_take_comes_back_unchanged() -> None:
    take = parse_bvh(shared_data("mocap") / "131_01.bvh")
    same, scale = to_cmu(take, "auto")
    assert same is take and scale is None


def test_cc_base_retargeting_keeps_bone_directions_and_twist() -> None:
    src = dance_take()
    cmu, scale = to_cmu(src, "cc_base")
    assert scale == 1.0
    assert [j.name for j in cmu.joints if not j.end_site][:6] == [
        "Hips",
        "LHipJoint",
        "LeftHip",
        "LeftKnee",
        "LeftAnkle",
        "LeftToe",
    ]
    pos, rot = world_transforms(cmu, 1.0)
    src_pos, src_rot = world_transforms(src, 0.01)
    ours, theirs = index(cmu), index(src)
    cc = JOINT_MAPS["cc_base"].joints
    for a, b in CC_BONES:
        u = pos[:, ours[b]] - pos[:, ours[a]]
        v = src_pos[:, theirs[cc[b]]] - src_pos[:, theirs[cc[a]]]
        cos = np.sum(u * v, 1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1e-3, (a, b)
    for name in ("LeftWrist", "Head", "LeftAnkle", "RightElbow", "Chest2"):
        # twist survives: the CMU joint's world frame is the source's times a constant
        rel = src_rot[theirs[cc[name]]].inv() * rot[ours[name]]
        drift = (rel[0].inv() * rel).magnitude()
        assert np.degrees(drift).max() < 1e-3, name
    # the dancer stands on the floor at CMU's proportions: hips ~0.85 m, feet near y = 0
    assert 0.75 < np.median(pos[:, 0, 1]) < 0.95
    feet = pos[:, [ours["LeftToe"], ours["RightToe"]], 1].min(axis=1)
    assert np.abs(np.median(feet)) < 0.06


def test_mixamo_map_on_a_renamed_cmu_take_gives_the_take_back() -> None:
    path = shared_data("mocap") / "131_02.bvh"
    orig = parse_bvh(path)
    mixamo = parse_bvh_text(mixamo_text(path), "mx.bvh")
    cmu, scale = to_cmu(mixamo)
    assert [j.name for j in cmu.joints] == [j.name for j in orig.joints]
    want, _ = forward_kinematics(orig, detect_unit_scale(orig))
    got, _ = forward_kinematics(cmu, scale or 1.0)
    err = np.linalg.norm(want - got, axis=2)
    names = index(orig)
    for name in ("Chest2", "LeftShoulder", "LeftElbow", "LeftWrist", "RightWrist"):
        assert err[:, names[name]].max() < 1e-5, name  # 0.01 mm
    # the legs hang from CMU's hip joints, which Mixamo has not: held at rest, within 2 cm
    for name in ("LeftKnee", "RightAnkle", "LeftToe"):
        assert err[:, names[name]].max() < 0.02, name


def test_the_mirror_swaps_the_sides_and_twice_is_the_take() -> None:
    cmu, _ = to_cmu(dance_take(), "cc_base")
    mirror = mirror_cmu(cmu)
    pos, _ = forward_kinematics(cmu, 1.0)
    mpos, _ = forward_kinematics(mirror, 1.0)
    names = index(cmu)
    left, right = mpos[:, names["LeftWrist"]], pos[:, names["RightWrist"]]
    # the CMU skeleton is symmetric to a few millimetres
    np.testing.assert_allclose(left * [-1, 1, 1], right, atol=0.03)
    back, _ = forward_kinematics(mirror_cmu(mirror), 1.0)
    np.testing.assert_allclose(back, pos, atol=1e-6)


@pytest.mark.parametrize("skeleton", ["cmu", "cc_base", "mixamo"])
def test_one_take_of_each_skeleton_encodes(skeleton: str) -> None:
    if skeleton == "cc_base":
        take = dance_take("cmu_05_11.bvh")
    elif skeleton == "mixamo":
        take = parse_bvh_text(mixamo_text(shared_data("mocap") / "131_03.bvh"), "mx.bvh")
    else:
        take = parse_bvh(shared_data("mocap") / "131_03.bvh")
    cmu, scale = to_cmu(take)
    phrases = encode_take(cmu, fps=30.0, audio=AudioConfig(), unit_scale=scale)
    assert phrases
    z = np.concatenate([p.motion for p in phrases])
    assert np.isfinite(z).all() and z.shape[1] == 25
    assert 0.2 < np.median(z[:, 16]) < 1.0  # tension of a body, not of a folded one
    assert np.median(z[:, 17]) > 0.01  # the body moves


def test_encode_bvh_cli_reads_a_dance_take_and_its_mirror(tmp_path: Path) -> None:
    take = shared_data("mocap-dance") / "cmu_05_11.bvh"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "cc_motiongen",
            "encode-bvh",
            str(take),
            "--out",
            str(tmp_path),
            "--skeleton",
            "cc_base",
            "--mirror",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    a = np.load(tmp_path / "cmu_05_11" / "p000.motion.npy")
    b = np.load(tmp_path / "cmu_05_11_mirror" / "p000.motion.npy")
    meta = json.loads((tmp_path / "cmu_05_11" / "metadata.json").read_text())
    assert meta["style"] == "mocap" and a.shape == b.shape
    # the mirror walks the mirrored path: x flips, height and tension stay
    np.testing.assert_allclose(b[:, 0], -a[:, 0], atol=0.02)
    np.testing.assert_allclose(b[:, 16], a[:, 16], atol=0.02)
    angles = Rotation.from_quat(a[:, 9:13], scalar_first=True).magnitude()
    assert np.isfinite(angles).all()
