"""The proof of inverse, where the latent decides: decode, write BVH, read it back with the
package's parser, encode with ``data/mocap.py``'s own signals, and compare with the latent.

The decoder takes the root's horizontal position and heading (yaw) from the latent exactly; its
height and tilt come from the capture. The encoder low-passes every joint path and the root
orientation (Gaussian, sigma 1/30 s) and subtracts the first frame's root position, so the
horizontal path and the heading are compared with z passed through that same filter, and the
horizontal velocity is the contract's derivative of both.
Tension, momentum and stability are compared frame by frame as relative errors, the denominator
floored (``REL_FLOOR``) so a near-zero target does not turn a micro-difference into 1000 %.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from cc_motiongen.contract import sign_continuous, time_derivative
from cc_motiongen.data.bvh import parse_bvh_text
from cc_motiongen.data.latents import quat_normalize
from cc_motiongen.data.mocap import SMOOTH_S, kinematic_beats, take_signals
from cc_motiongen.render.bvh_out import bvh_text
from cc_motiongen.render.decode import DecodedMotion
from cc_motiongen.render.quat import heading
from cc_motiongen.types import MotionDim

REL_FLOOR = {"tension": 0.05, "momentum": 0.01, "stability": 0.05}
CONTACT_M = 0.02  # a foot joint this close to the floor is in contact


@dataclass(frozen=True)
class InverseReport:
    frames: int
    position_mm: float  # max horizontal |root - filtered z root|
    yaw_deg: float  # max difference of the headings
    velocity_mm_s: float  # max horizontal velocity difference
    relative: dict[str, tuple[float, float]]  # channel -> (median, 95th percentile)
    beats_on_wraps: float  # share of z's phase wraps with a kinematic beat within one frame
    bone_length_change_m: float
    lowest_foot_m: float
    foot_skating_m_s: float  # mean horizontal speed of foot joints in contact


def filtered(z: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """z's root position (first frame subtracted) and orientation as the encoder filters them."""
    sigma = SMOOTH_S * fps
    pos = gaussian_filter1d(
        z[:, MotionDim.POSITION].astype(np.float64), sigma, axis=0, mode="nearest"
    )
    q = sign_continuous(z[:, MotionDim.QUATERNION].astype(np.float64))
    q = quat_normalize(gaussian_filter1d(q, sigma, axis=0, mode="nearest"))
    return pos - pos[0], q


def _beats_on_wraps(z: np.ndarray, beats_s: np.ndarray, fps: float) -> float:
    wraps = np.flatnonzero(np.diff(z[:, MotionDim.PHASE]) < -0.5) + 1
    if wraps.size == 0:
        return 1.0
    frames = beats_s * fps
    near = [np.min(np.abs(frames - w)) <= 1.0 + 1e-6 if frames.size else False for w in wraps]
    return float(np.mean(near))


def _skeleton_figures(motion: DecodedMotion) -> tuple[float, float, float]:
    """Bone-length change (m), lowest foot joint (m) and foot skating (m/s) of the decoding."""
    sk, joints = motion.skeleton, motion.joints
    bones = np.linalg.norm(joints[:, 1:] - joints[:, sk.parents[1:]], axis=2)
    change = float(np.abs(bones - np.linalg.norm(sk.offsets[1:], axis=1)).max())
    feet = joints[:, sk.lower]
    speed = np.linalg.norm(
        time_derivative(feet[..., [0, 2]].reshape(motion.frames, -1), motion.fps).reshape(
            motion.frames, -1, 2
        ),
        axis=2,
    )
    contact = feet[..., 1] < CONTACT_M
    skating = float(speed[contact].mean()) if contact.any() else 0.0
    return change, float(feet[..., 1].min()), skating


def inverse_report(z: np.ndarray, motion: DecodedMotion) -> InverseReport:
    """Every figure of the inverse property for latent ``z`` and its decoding ``motion``."""
    fps = motion.fps
    take = parse_bvh_text(bvh_text(motion), "<decoded>")
    sig = take_signals(take, fps)
    pos, q = filtered(z, fps)
    n = min(sig.times.size, z.shape[0])
    yaw = np.angle(np.exp(1j * (heading(sig.quaternion[:n]) - heading(q[:n]))))
    flat = [0, 2]
    relative = {}
    for name, channel in (
        ("tension", MotionDim.TENSION),
        ("momentum", MotionDim.MOMENTUM),
        ("stability", MotionDim.STABILITY),
    ):
        want = z[:n, channel].astype(np.float64)
        err = np.abs(getattr(sig, name)[:n] - want) / np.maximum(np.abs(want), REL_FLOOR[name])
        relative[name] = (float(np.median(err)), float(np.percentile(err, 95)))
    change, lowest, skating = _skeleton_figures(motion)
    return InverseReport(
        frames=int(sig.times.size),
        position_mm=1000 * float(np.abs(sig.position[:n, flat] - pos[:n, flat]).max()),
        yaw_deg=float(np.degrees(np.abs(yaw)).max()),
        velocity_mm_s=1000
        * float(np.abs(time_derivative(sig.position[:n, flat] - pos[:n, flat], fps)).max()),
        relative=relative,
        beats_on_wraps=_beats_on_wraps(z, kinematic_beats(sig), fps),
        bone_length_change_m=change,
        lowest_foot_m=lowest,
        foot_skating_m_s=skating,
    )
