"""The motion-matching decoder: the latent's root path and heading exactly, planted feet that
stay, head and limbs inside the capture's ranges, beats landing, the asset's refusal, and the
exported BVH read back by an independent reader (bvhio)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from cc_motiongen.errors import DataError
from cc_motiongen.render import quat
from cc_motiongen.render.bvh_out import write_bvh
from cc_motiongen.render.database import (
    CHECKSUM_NAME,
    DATABASE_NAME,
    asset_path,
    load_database,
    read_database,
)
from cc_motiongen.render.decode import decode_motion
from cc_motiongen.render.match_features import root_yaw
from cc_motiongen.render.matching import WARP, match
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.body_beats import head_angle, measure_body


def wild_latent(frames: int = 300, fps: float = 30.0) -> np.ndarray:
    """A latent no body can follow: tension far below any dancer's, a spinning and wobbling
    heading, a root that runs circles, phase at 2 beats a second (what folded limbs and threw
    heads under the old optimiser)."""
    t = np.arange(frames) / fps
    z = np.zeros((frames, 25), np.float32)
    z[:, 0] = 0.8 * np.sin(0.9 * t)
    z[:, 2] = 0.8 * np.cos(0.9 * t) - 0.8
    yaw = 2.0 * t + 0.3 * np.sin(2 * np.pi * 4 * t)
    z[:, MotionDim.QUATERNION] = quat.from_yaw(yaw)
    z[:, MotionDim.TENSION] = 0.05
    z[:, MotionDim.MOMENTUM] = 3.0
    z[:, MotionDim.STABILITY] = 0.2
    z[:, MotionDim.PHASE] = np.mod(2.0 * t, 1.0)
    return z


def test_root_path_and_heading_are_the_latents_exactly(cmu_latent, cmu_decoded) -> None:
    np.testing.assert_allclose(
        cmu_decoded.root_position[:, [0, 2]], cmu_latent[:, [0, 2]], atol=1e-6
    )
    want = root_yaw(cmu_latent.astype(np.float64))
    got = np.unwrap(quat.heading(cmu_decoded.root_quaternion))
    assert np.degrees(np.abs(got - want)).max() < 1e-4


def test_a_planted_foot_stays_within_a_centimetre(cmu_decoded) -> None:
    z = wild_latent()
    for motion in (cmu_decoded, decode_motion(z, 30.0)):
        sk, lock = motion.skeleton, motion.foot_lock
        assert lock is not None and (lock > 0.999).mean() > 0.2  # feet are planted often
        for f, toe in enumerate(("LeftToe", "RightToe")):
            path = motion.joints[:, sk.index(toe), :]
            held = (lock[1:, f] > 0.999) & (lock[:-1, f] > 0.999)
            step = np.linalg.norm(np.diff(path[:, [0, 2]], axis=0), axis=1)[held]
            assert step.max() < 0.002  # per frame
            # over a whole contact the ball stays where it touched down
            edges = np.flatnonzero(np.diff(np.r_[0, (lock[:, f] > 0.999).astype(int), 0]))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                drift = np.linalg.norm(path[a:b, [0, 2]] - path[a, [0, 2]], axis=1)
                assert drift.max() < 0.01, (toe, a, b)


def test_head_and_limbs_stay_in_the_captures_ranges_under_a_wild_latent() -> None:
    db = load_database()
    motion = decode_motion(wild_latent(), 30.0)
    head = head_angle(motion.joints, motion.skeleton.names)
    assert np.percentile(head, 95) <= 90.0 and head.max() <= 125.0
    body = measure_body(motion.joints, motion.skeleton.names, 30.0)
    assert body.wrist_distance >= 0.2  # hands are not pressed together
    sk = motion.skeleton
    local = quat.from_rotvec(motion.local)
    swing, twist = quat.swing_twist(local, db.twist_axis[None])
    for name in ("lowerneck", "Neck", "Head", "LeftShoulder", "RightElbow", "LeftWrist"):
        s = sk.slot[name]
        assert swing[:, s].max() <= db.limits[s, 0] + 1e-6, name
        assert twist[:, s].min() >= db.limits[s, 1] - 1e-6, name
        assert twist[:, s].max() <= db.limits[s, 2] + 1e-6, name
    bones = np.linalg.norm(motion.joints[:, 1:] - motion.joints[:, sk.parents[1:]], axis=2)
    assert np.abs(bones - np.linalg.norm(sk.offsets[1:], axis=1)).max() < 1e-9
    assert motion.joints[..., 1].min() > -0.005  # nothing under the floor
    assert motion.stats is not None and motion.stats.max_drop_m <= 0.03 + 1e-9


def test_segments_are_warped_within_range_and_land_on_the_beats(cmu_latent) -> None:
    db = load_database()
    schedule = match(db, cmu_latent.astype(np.float64), 30.0, exclude=("131_03",))
    assert WARP[0] - 1e-9 <= schedule.warp.min() and schedule.warp.max() <= WARP[1] + 1e-9
    assert 0 < schedule.switches < schedule.searches + 1
    left_out = [i for i, n in enumerate(db.take_names) if n.startswith("131_03")]
    used = db.take_of[np.round(schedule.current).astype(int)]
    assert not np.isin(used, left_out).any()


def test_the_captures_beats_as_played_follow_the_latents_phase() -> None:
    """The capture's kinematic beats counted (``beat_count``), read where the schedule plays,
    sit on the latent's phase modulo one beat: a median miss under 0.15 beat on the frames
    without a blend (a schedule that only matched the latent's tempo missed by 0.3, about what
    a random offset gives, 0.25)."""
    db = load_database()
    z = wild_latent(600).astype(np.float64)
    schedule = match(db, z, 30.0)
    played = np.interp(schedule.current, np.arange(db.frames), db.beat_count)
    latent = np.unwrap(2 * np.pi * z[:, MotionDim.PHASE]) / (2 * np.pi)
    miss = np.abs(np.mod(played - latent + 0.5, 1.0) - 0.5)[schedule.weight >= 1]
    assert np.median(miss) < 0.15, np.median(miss)
    assert WARP[0] - 1e-9 <= schedule.warp.min() and schedule.warp.max() <= WARP[1] + 1e-9


def test_two_songs_give_two_dances() -> None:
    a = wild_latent()
    b = a.copy()
    b[:, MotionDim.TENSION] = 0.9
    b[:, MotionDim.MOMENTUM] = 0.05
    b[:, MotionDim.STABILITY] = 0.95
    ma, mb = decode_motion(a, 30.0), decode_motion(b, 30.0)
    pa = ma.joints - ma.joints[:, :1]
    pb = mb.joints - mb.joints[:, :1]
    assert np.linalg.norm(pa - pb, axis=2).mean() > 0.1  # different poses, same root


def test_a_damaged_or_missing_database_is_refused_naming_it(tmp_path: Path) -> None:
    path = tmp_path / DATABASE_NAME
    shutil.copyfile(asset_path(DATABASE_NAME), path)
    sha = asset_path(CHECKSUM_NAME).read_text().split()[0]
    assert read_database(path, sha).frames > 1000
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(DataError) as info:
        read_database(path, sha)
    assert str(path) in str(info.value) and "checksum" in str(info.value)
    with pytest.raises(DataError, match="missing"):
        read_database(tmp_path / "gone.npz", sha)


def test_the_exported_bvh_reads_back_in_bvhio(tmp_path: Path, cmu_decoded) -> None:
    bvhio = pytest.importorskip("bvhio")
    path = write_bvh(tmp_path / "dance.bvh", cmu_decoded)
    root = bvhio.readAsHierarchy(str(path))
    names = [j.Name for j, _, _ in root.layout()]
    sk = cmu_decoded.skeleton
    assert names[:3] == ["Hips", "LHipJoint", "LeftHip"] and "Head" in names
    assert len([n for n in names if not n.endswith("_end")]) >= 31
    for frame in (0, cmu_decoded.frames // 2, cmu_decoded.frames - 1):
        root.loadPose(frame)
        for name in ("Hips", "LeftToe", "Head", "RightWrist"):
            joint = root.filter(name)[0]
            got = np.array(joint.PositionWorld)
            np.testing.assert_allclose(got, cmu_decoded.joints[frame, sk.index(name)], atol=1e-4)
