"""Resampling a decoded skeleton to another frame rate (``export --fps``, ``render --fps``).

The root position is interpolated linearly, rotations by spherical interpolation (slerp per
joint), so bone lengths stay exact and no quaternion is averaged.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from cc_motiongen.render.checks import check_fps
from cc_motiongen.render.decode import DecodedMotion
from cc_motiongen.render.skeleton import fk_numpy


def resample_motion(motion: DecodedMotion, fps: float) -> DecodedMotion:
    """``motion`` at ``fps``, the same duration (frames ``round(duration * fps)``, at least 2)."""
    fps = check_fps(fps, "--fps")
    if abs(fps - motion.fps) < 1e-9:
        return motion
    src = np.arange(motion.frames) / motion.fps
    frames = max(2, round(motion.duration * fps))
    times = np.clip(np.arange(frames) / fps, 0.0, src[-1])
    position = np.stack([np.interp(times, src, motion.root_position[:, k]) for k in range(3)], 1)
    root = Slerp(src, Rotation.from_quat(motion.root_quaternion, scalar_first=True))(times)
    local = np.stack(
        [
            Slerp(src, Rotation.from_rotvec(motion.local[:, r]))(times).as_rotvec()
            for r in range(motion.local.shape[1])
        ],
        axis=1,
    )
    joints = fk_numpy(motion.skeleton, position, root.as_matrix(), local)
    return replace(
        motion,
        fps=fps,
        root_position=position,
        root_quaternion=root.as_quat(scalar_first=True),
        local=local,
        joints=joints,
        foot_lock=None,  # per frame of the decoding's own rate
    )
