"""The floor frame: a rigid motion of the floor that keeps the latent contract exactly."""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.config import Settings, settings_from_dict, settings_to_dict
from cc_motiongen.data.floor_frame import (
    FloorFrame,
    frame_at,
    from_floor,
    heading_of,
    in_own_floor,
    to_floor,
)
from cc_motiongen.data.latents import assemble_latent, quat_from_rotvec, quat_multiply
from cc_motiongen.errors import ShapeError
from cc_motiongen.types import MotionDim

FPS = 30.0


def dancer(seed: int, frames: int = 90) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random smooth root path and orientation, and its latent."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / FPS
    position = np.stack(
        [2.0 + np.sin(1.3 * t), 0.05 * np.sin(6 * t), -1.0 + 0.7 * np.cos(0.9 * t)], axis=1
    )
    rotvec = np.stack([0.1 * np.sin(4 * t), 2.0 + 1.5 * t, 0.05 * np.cos(3 * t)], axis=1)
    quat = quat_from_rotvec(rotvec + rng.normal(0, 1e-3, rotvec.shape))
    scalars = [rng.uniform(0, 1, frames) for _ in range(4)]
    return position, quat, assemble_latent(position, quat, *scalars, FPS)


def test_own_floor_frame_starts_at_origin_facing_forward() -> None:
    _, _, motion = dancer(0)
    floor = in_own_floor(motion)
    assert floor[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert floor[0, 2] == pytest.approx(0.0, abs=1e-6)
    assert heading_of(floor[0, MotionDim.QUATERNION]) == pytest.approx(0.0, abs=1e-6)
    assert heading_of(motion[0, MotionDim.QUATERNION]) != pytest.approx(0.0, abs=0.1)
    np.testing.assert_allclose(floor[:, 1], motion[:, 1], atol=1e-6)  # the height is kept
    scalars = [MotionDim.TENSION, MotionDim.MOMENTUM, MotionDim.STABILITY, MotionDim.PHASE]
    np.testing.assert_array_equal(floor[:, scalars], motion[:, scalars])


def test_change_of_frame_is_the_latent_of_the_moved_dancer() -> None:
    """Every derived channel (velocity, acceleration, angular velocity, curvature) of the moved
    motion is what the contract derives from the moved position and orientation."""
    position, quat, motion = dancer(1)
    frame = FloorFrame((0.7, -2.5), 1.1)
    moved = from_floor(motion, frame)
    c, s = np.cos(1.1), np.sin(1.1)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    expected_position = position @ rot.T + np.array([0.7, 0.0, -2.5])
    r = np.array([np.cos(0.55), 0.0, np.sin(0.55), 0.0])
    scalars = [motion[:, k] for k in (16, 17, 21, 22)]
    expected = assemble_latent(expected_position, quat_multiply(r[None], quat), *scalars, FPS)
    np.testing.assert_allclose(moved, expected, atol=2e-4)


def test_round_trip_and_frames() -> None:
    _, _, motion = dancer(2)
    frame = frame_at(motion, 40)
    back = from_floor(to_floor(motion, frame), frame)
    np.testing.assert_allclose(back, motion, atol=1e-5)
    assert to_floor(motion, frame).dtype == motion.dtype
    assert to_floor(motion, frame)[40, [0, 2]] == pytest.approx([0.0, 0.0], abs=1e-5)


def test_bad_shape_is_a_typed_error() -> None:
    with pytest.raises(ShapeError, match="floor frame"):
        in_own_floor(np.zeros((10, 24), np.float32))


def test_a_model_stored_before_the_floor_frame_was_trained_in_the_world() -> None:
    stored = settings_to_dict(Settings())
    del stored["data"]["phrase_frame"]
    assert settings_from_dict(stored).data.phrase_frame == "world"
    floor = Settings(data={"phrase_frame": "floor"})
    assert settings_from_dict(settings_to_dict(floor)).data.phrase_frame == "floor"
