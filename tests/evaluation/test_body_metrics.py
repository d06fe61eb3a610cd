"""Body-space metrics: the SMPL-24 map, AIST++'s features (the kinetic fix), KID, the proxies."""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.errors import DataError, ShapeError
from cc_motiongen.evaluation.body import FID_MIN_RATIO, distance_estimates, windows
from cc_motiongen.evaluation.body_features import (
    GEOMETRIC_DIM,
    KINETIC_DIM,
    geometric_features,
    kinetic_features,
)
from cc_motiongen.evaluation.proxy import matthews, proxy_estimates, rank_correlation
from cc_motiongen.evaluation.stats import kernel_distance
from cc_motiongen.render.skeleton import Skeleton, cmu, fk_numpy
from cc_motiongen.render.smpl import CMU_FOR_SMPL24, SMPL24_NAMES, smpl24_indices, smpl24_joints

FPS = 30.0


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return cmu()


@pytest.fixture(scope="module")
def rest(skeleton: Skeleton) -> np.ndarray:
    """``(24, 3)`` SMPL joints of the CMU rest pose, standing at the origin."""
    zero = np.zeros((1, skeleton.rotating.size, 3))
    joints = fk_numpy(skeleton, np.array([[0.0, 0.9, 0.0]]), np.eye(3)[None], zero)
    return smpl24_joints(joints, skeleton)[0]


def test_the_smpl24_map_puts_each_joint_where_smpl_has_it(skeleton, rest) -> None:
    assert len(SMPL24_NAMES) == len(CMU_FOR_SMPL24) == 24
    idx = smpl24_indices(skeleton)
    assert len(set(idx.tolist())) == 24  # one to one
    name = dict(zip(SMPL24_NAMES, range(24), strict=True))
    y = rest[:, 1]
    # head above neck above chest above pelvis above knees above ankles; toes forward of ankles
    assert y[name["head"]] > y[name["neck"]] > y[name["spine3"]] > y[name["pelvis"]]
    assert y[name["pelvis"]] > y[name["left_knee"]] > y[name["left_ankle"]] >= y[name["left_foot"]]
    for side in ("left", "right"):
        upper = np.linalg.norm(rest[name[f"{side}_shoulder"]] - rest[name[f"{side}_elbow"]])
        assert 0.2 < upper < 0.4  # a humerus
        assert np.linalg.norm(rest[name[f"{side}_hand"]] - rest[name[f"{side}_wrist"]]) > 0.02
    left_x = [rest[name[f"left_{j}"], 0] for j in ("hip", "shoulder", "ankle")]
    right_x = [rest[name[f"right_{j}"], 0] for j in ("hip", "shoulder", "ankle")]
    assert all(np.sign(a) == -np.sign(b) != 0 for a, b in zip(left_x, right_x, strict=True))


def test_a_skeleton_without_a_mapped_joint_is_one_clear_error(skeleton) -> None:
    names = tuple("Spine2" if n == "Chest2" else n for n in skeleton.names)
    other = Skeleton(names, skeleton.parents, skeleton.offsets, skeleton.orders, skeleton.end_site)
    with pytest.raises(DataError, match="Chest2"):
        smpl24_indices(other)


def body_path(rest: np.ndarray, frames: int, velocity, accel=(0.0, 0.0, 0.0)) -> np.ndarray:
    t = np.arange(frames)[:, None] / FPS
    shift = np.asarray(velocity) * t + 0.5 * np.asarray(accel) * t**2
    return rest[None] + shift[:, None, :]


def test_kinetic_features_of_uniform_motion_and_constant_acceleration(rest) -> None:
    """By hand: moving at (1, 2, 0) m/s, horizontal energy |v_xz|^2 = 1, vertical v_y^2 = 4,
    expenditure 0 for every joint; accelerating at 3 m/s^2 along z, expenditure exactly 3.
    The published formula (``p[k] - p[k-1] / dt``) would give about |p| / dt^2 for a body at
    rest, far from 0: the fix is what makes the first case 0."""
    feats = kinetic_features(body_path(rest, 40, (1.0, 2.0, 0.0)), FPS).reshape(24, 3)
    assert feats.shape == (24, 3) and KINETIC_DIM == 72
    np.testing.assert_allclose(feats[:, 0], 1.0, atol=1e-9)
    np.testing.assert_allclose(feats[:, 1], 4.0, atol=1e-9)
    np.testing.assert_allclose(feats[:, 2], 0.0, atol=1e-6)
    accelerating = kinetic_features(body_path(rest, 40, (0.0, 0.0, 0.0), (0.0, 0.0, 3.0)), FPS)
    np.testing.assert_allclose(accelerating.reshape(24, 3)[:, 2], 3.0, rtol=1e-6)
    # where the body stands does not matter once the precedence is fixed
    moved = body_path(rest, 40, (1.0, 2.0, 0.0)) + np.array([5.0, 0.0, -3.0])
    np.testing.assert_allclose(kinetic_features(moved, FPS), feats.ravel(), atol=1e-6)


def test_geometric_features_of_a_still_and_a_fast_body(rest) -> None:
    still = geometric_features(body_path(rest, 20, (0.0, 0.0, 0.0)), FPS)
    assert still.shape == (GEOMETRIC_DIM,) and ((still == 0) | (still == 1)).all()
    fast_col = 31  # the pelvis faster than 2.3 humerus lengths per second
    assert still[fast_col] == 0.0
    fast = geometric_features(body_path(rest, 20, (1.0, 0.0, 0.0)), FPS)  # 1 m/s > 0.59 m/s
    assert fast[fast_col] == 1.0 and fast[12] == 1.0 and fast[13] == 1.0  # wrists fast too
    lying = 28  # neck -> pelvis within 70-110 degrees of the vertical: a body lying down
    assert still[lying] == 0.0
    flat = body_path(rest, 20, (0.0, 0.0, 0.0))[..., [0, 2, 1]]  # y and z swapped: lying
    assert geometric_features(flat, FPS)[lying] == 1.0
    with pytest.raises(ShapeError, match="SMPL-24"):
        geometric_features(np.zeros((20, 23, 3)), FPS)


def test_kid_is_near_zero_for_one_distribution_and_grows_with_a_shift() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(200, 8)), rng.normal(size=(200, 8))
    same = kernel_distance(a, b)
    shifted = kernel_distance(a, b + 1.0)
    assert abs(same) < 0.05 < shifted
    assert np.isnan(kernel_distance(a[:1], b))


def test_fid_is_left_out_below_twice_the_feature_dimension() -> None:
    rng = np.random.default_rng(1)
    target = rng.normal(size=(80, 32))
    few = [rng.normal(size=(10, 32)) for _ in range(3)]  # 30 rows < 2 x 32
    fid, kid = distance_estimates(few, target, seed=0)
    assert np.isnan(fid.value) and fid.n == 30 and np.isfinite(kid.value)
    many = [rng.normal(size=(25, 32)) for _ in range(3)]  # 75 rows >= 64
    fid, kid = distance_estimates(many, rng.normal(size=(70, 32)), seed=0)
    assert FID_MIN_RATIO * 32 <= 70 and np.isfinite(fid.value) and fid.low <= fid.value


def test_windows_cut_two_seconds_every_second() -> None:
    parts = windows(np.zeros((150, 24, 3)), FPS)
    assert len(parts) == 4 and all(p.shape[0] == 60 for p in parts)
    assert len(windows(np.zeros((40, 24, 3)), FPS)) == 1


def test_proxy_correlations_by_hand() -> None:
    from cc_motiongen.evaluation.proxy import CandidatePairs

    assert rank_correlation(np.array([1, 2, 3, 4.0]), np.array([10, 20, 30, 45.0])) == 1.0
    assert np.isnan(rank_correlation(np.array([1, 2, 3.0]), np.array([5, 5, 5.0])))
    truth = np.array([True, True, False, False])
    assert matthews(truth, truth) == 1.0 and matthews(truth, ~truth) == -1.0
    assert np.isnan(matthews(truth, np.ones(4, bool)))

    def pairs(bas: list[float], music: list[float]) -> CandidatePairs:
        n = len(bas)
        return CandidatePairs(
            musicality=np.array(music),
            body_bas=np.array(bas),
            jerk=np.arange(n, dtype=float),
            body_jitter=np.arange(n, dtype=float) ** 2,
            sanity_pass=np.arange(n) % 2 == 0,
            body_pass=np.arange(n) % 2 == 0,
        )

    est = proxy_estimates(
        [
            pairs([0.1, 0.2, 0.3, 0.4], [0.1, 0.2, 0.3, 0.4]),  # follows: rho 1
            pairs([0.4, 0.3, 0.2, 0.1], [0.1, 0.2, 0.3, 0.4]),  # against: rho -1
            pairs([0.30, 0.31, 0.30, 0.31], [0.1, 0.2, 0.3, 0.4]),  # BAS spread < 0.02: left out
        ],
        seed=0,
    )
    assert est["musicality_vs_body_bas"].value == 0.0 and est["musicality_vs_body_bas"].n == 2
    assert est["jerk_vs_body_jitter"].value == 1.0 and est["jerk_vs_body_jitter"].n == 3
    assert est["sanity_vs_body"].value == 1.0
