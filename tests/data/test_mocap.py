"""The BVH encoder: parsing, forward kinematics, units and the latents of real CMU takes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from inputs_data import read_track
from scipy.spatial.transform import Rotation

from cc_motiongen.config import AudioConfig, DataConfig, MotionConfig
from cc_motiongen.contract import angular_velocity, time_derivative
from cc_motiongen.data.bvh import (
    UNIT_CANDIDATES,
    detect_unit_scale,
    forward_kinematics,
    parse_bvh,
    parse_bvh_text,
)
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.data.mocap import encode_bvh, encode_take, kinematic_beats, take_signals
from cc_motiongen.errors import DataError
from cc_motiongen.types import MotionDim
from real_data import shared_data

FPS = 30.0
MAX_SPEED = 5.0  # m/s: nobody in these takes runs faster

TWO_JOINTS = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {order}
  JOINT arm
  {{
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {{
      OFFSET 0 2 0
    }}
  }}
}}
MOTION
Frames: 2
Frame Time: 0.5
{frames}
"""


def two_joint_take(order: str, frames: str):
    text = TWO_JOINTS.replace("{order}", order).replace("{{", "{").replace("}}", "}")
    return parse_bvh_text(text.replace("{frames}", frames), "two.bvh")


# ---------------------------------------------------------------- parsing and kinematics


def test_parse_reads_hierarchy_channels_and_frames() -> None:
    take = two_joint_take("Zrotation Yrotation Xrotation", "1 2 3 0 0 0 0 0 0\n1 2 3 0 0 0 0 0 0")
    assert [j.name for j in take.joints] == ["hips", "arm", "End Site"]
    assert [j.parent for j in take.joints] == [-1, 0, 1]
    assert take.joints[0].channels[3:] == ("Zrotation", "Yrotation", "Xrotation")
    assert take.frames.shape == (2, 9) and take.fps == 2.0


def test_forward_kinematics_composes_rotations_in_the_files_channel_order() -> None:
    angles = (30.0, -50.0, 70.0)
    for order in ("ZYX", "XYZ", "YXZ"):
        channels = " ".join(f"{axis}rotation" for axis in order)
        values = " ".join(f"{a}" for a in angles)
        take = two_joint_take(channels, f"1 2 3 {values} 0 0 0\n1 2 3 {values} 10 20 30")
        pos, root = forward_kinematics(take, 1.0)
        matrices = [
            Rotation.from_euler(axis, a, degrees=True).as_matrix()
            for axis, a in zip(order, angles, strict=True)
        ]
        r = matrices[0] @ matrices[1] @ matrices[2]  # v' = R1 R2 R3 v, in the listed order
        np.testing.assert_allclose(pos[0, 1], [1, 2, 3] + r @ [1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(pos[0, 2], pos[0, 1] + r @ [0, 2, 0], atol=1e-12)
        quat = Rotation.from_matrix(r).as_quat(scalar_first=True)
        assert abs(abs(np.dot(root[0], quat)) - 1.0) < 1e-12
        arm = Rotation.from_euler("ZXY", [10, 20, 30], degrees=True).as_matrix()
        np.testing.assert_allclose(pos[1, 2], pos[1, 1] + r @ arm @ [0, 2, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (TWO_JOINTS.replace("Frames: 2", "Frames: 3"), "does not match the hierarchy"),
        (TWO_JOINTS.replace("Xrotation Yrotation", "Wrotation Yrotation"), "unknown BVH channel"),
        (TWO_JOINTS.replace("Frame Time: 0.5", "Frame Time: 0"), "positive frame time"),
        (TWO_JOINTS.replace("OFFSET 1 0 0", "OFFSET 1 zero 0"), "number expected"),
        ("HIERARCHY\nROOT hips\n{\n OFFSET 0 0", "ends early"),
    ],
)
def test_malformed_bvh_is_a_clear_data_error(text: str, match: str) -> None:
    text = text.replace("{order}", "Zrotation Yrotation Xrotation")
    text = text.replace("{{", "{").replace("}}", "}").replace("{frames}", "0 " * 18)
    with pytest.raises(DataError, match=match) as info:
        parse_bvh_text(text, "bad.bvh")
    assert "bad.bvh" in str(info.value)


def test_cmu_units_are_detected_and_the_skeleton_is_human_sized(mocap_files) -> None:
    take = parse_bvh(mocap_files[0])
    assert take.frames.shape == (994, 96) and take.fps == pytest.approx(120.0, rel=1e-4)
    scale = detect_unit_scale(take)
    assert scale == UNIT_CANDIDATES["cmu"]
    pos, _ = forward_kinematics(take, scale)
    hip_height = pos[:, 0, 1] - pos[:, :, 1].min(axis=1)
    assert 0.75 < float(np.median(hip_height)) < 1.05  # metres


# ---------------------------------------------------------------- the encoded latents


def test_encoded_cmu_takes_meet_the_latent_contract(mocap_files) -> None:
    audio = AudioConfig()
    for path in mocap_files:
        phrases = encode_take(parse_bvh(path), fps=FPS, audio=audio)
        assert phrases, path.name
        for e in phrases:
            m = e.motion.astype(np.float64)
            assert np.isfinite(m).all()
            pos, vel = m[:, MotionDim.POSITION], m[:, MotionDim.VELOCITY]
            np.testing.assert_allclose(vel, time_derivative(pos, FPS), atol=1e-4)
            np.testing.assert_allclose(
                m[:, MotionDim.ACCELERATION], time_derivative(vel, FPS), atol=1e-3
            )
            q = m[:, MotionDim.QUATERNION]
            assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 1e-5
            assert np.sum(q[1:] * q[:-1], axis=1).min() > 0.98  # continuous, no sign flips
            np.testing.assert_allclose(
                m[:, MotionDim.ANGULAR_VELOCITY], angular_velocity(q, FPS), atol=1e-3
            )
            assert np.linalg.norm(vel, axis=1).max() < MAX_SPEED
            for channel in (MotionDim.TENSION, MotionDim.STABILITY):
                assert m[:, channel].min() >= 0.0 and m[:, channel].max() <= 1.0
            phase = m[:, MotionDim.PHASE]
            steps = np.diff(phase)
            assert phase.min() >= 0 and phase.max() < 1 and np.all((steps >= 0) | (steps < -0.5))


def test_root_path_is_plausible_in_metres(mocap_files) -> None:
    for path in mocap_files:
        signals = take_signals(parse_bvh(path), FPS)
        assert np.allclose(signals.position[0], 0.0)  # relative to the first frame
        travel = np.linalg.norm(signals.position[-1, [0, 2]])
        assert 0.3 < travel < 15.0, (path.name, travel)  # start-walk/hop-stop takes
        assert np.ptp(signals.position[:, 1]) < 1.0  # the hips bob, they do not fly
        beats = kinematic_beats(signals)
        assert beats.size >= 4 and np.diff(beats).min() >= 0.25


def test_encode_bvh_with_audio_writes_a_training_pair(tmp_path: Path, mocap_files) -> None:
    from cc_motiongen.data.loader import PhraseLoader

    audio = AudioConfig()
    song = analyze_audio(shared_data("loops") / "arovane_beat_a.flac", audio)
    folder = encode_bvh(mocap_files[1], tmp_path, audio=audio, song=song, offset=1.5)
    phrases = read_track(folder)
    assert phrases[0].meta["tempo"] == pytest.approx(song.tempo)
    loader = PhraseLoader(str(tmp_path), audio, DataConfig(), MotionConfig())
    assert len(loader) == len(phrases)
    for i, p in enumerate(phrases):
        loaded = loader.load(i)
        assert loaded.motion is not None and loaded.audio.frames > 0
        phase = p.motion[:, MotionDim.PHASE]
        frames = np.round(p.beats * FPS).astype(int)
        frames = frames[frames < phase.size]
        assert np.minimum(phase[frames], 1 - phase[frames]).max() < 0.1  # music beats: phase 0
        start = p.entry["start_time"] + 1.5  # song time of the phrase
        first = round(start * audio.fps)
        np.testing.assert_allclose(p.audio["rms"][:5], song.features.rms[first : first + 5])


def test_encode_bvh_cli_writes_motion_only_tracks(tmp_path: Path, mocap_files) -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "cc_motiongen",
            "encode-bvh",
            str(mocap_files[0]),
            str(mocap_files[2]),
            "--out",
            str(tmp_path),
            "--fps",
            "25",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "motion-only" in done.stdout
    for path in (mocap_files[0], mocap_files[2]):
        meta = json.loads((tmp_path / path.stem / "metadata.json").read_text())
        assert meta["motion_fps"] == 25.0 and meta["style"] == "mocap"
        motion = np.load(tmp_path / path.stem / "p000.motion.npy")
        assert motion.shape[1] == 25 and not (tmp_path / path.stem / "p000.audio.npz").exists()
