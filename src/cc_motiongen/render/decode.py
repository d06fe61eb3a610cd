"""The decoder: a ``(F, 25)`` motion latent -> an animated CMU skeleton (docs/render.md).

The inverse of ``data/mocap.py``'s encoder. The root is the latent's own: position (plus the
prior's standing hip height, the floor at y = 0) and orientation exactly, so velocity and angular
velocity follow by the contract. The latent does not say where the limbs are, only four of their
summaries; the rest of the pose is solved per frame, all frames at once:

1. **pose prior** (motion matching): each frame starts from the CMU pose nearest to its targets
   of tension and support distance (stability's d), smoothed over time;
2. **beat bounce**: phase drives a loop of the arms and spine whose speed falls to zero on each
   beat (angle ``2 pi (phi - sin(2 pi phi) / 2 pi)``), so the body's kinematic beats, the minima
   of its mean joint speed, land on the latent's phase wraps;
3. **solve**: Adam on the local joint rotations against the encoder's own definitions computed
   exactly as it computes them (the same Gaussian low-pass, derivative and formulas), so
   tension, momentum and stability come back; with the feet kept above the floor and on it
   where stability says the body is supported, joint limits (the prior's ranges widened),
   temporal smoothness and closeness to the prior's pose.

Bone lengths cannot change: the pose is joint rotations on fixed offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from cc_motiongen.data.mocap import SMOOTH_S, STABILITY_SCALE_M
from cc_motiongen.render.checks import check_fps, check_latent
from cc_motiongen.render.skeleton import (
    PosePrior,
    Skeleton,
    fk_numpy,
    fk_torch,
    load_prior,
    stability_of,
    support_distance,
    tension_of,
)
from cc_motiongen.types import MotionDim, time_derivative

SOLVE_STEPS = 120
LEARNING_RATE = 0.03
SOLVE_THREADS = 1  # many small ops: one thread beats two on a loaded 2-core CPU
ADAM_BETAS = (0.9, 0.999)
INIT_SMOOTH_FRAMES = 3.0  # Gaussian sigma of the motion-matched start, frames
BOUNCE_JOINTS = {"LeftShoulder": 0.35, "RightShoulder": 0.35, "lowerback": 0.08, "Neck": 0.1}
WEIGHTS = {
    "targets": 1.0,
    "floor": 1.0,
    "contact": 0.05,
    "limits": 1.0,
    "smooth": 0.02,
    "prior": 0.01,
}


@dataclass(frozen=True)
class DecodedMotion:
    """An animated skeleton: root (world, metres, floor at y = 0) and local joint rotations."""

    skeleton: Skeleton
    fps: float
    root_position: np.ndarray  # (F, 3) metres
    root_quaternion: np.ndarray  # (F, 4) (w, x, y, z)
    local: np.ndarray  # (F, R, 3) rotation vectors of the rotating joints, radians
    joints: np.ndarray  # (F, J, 3) world positions of every joint and end site, metres

    @property
    def frames(self) -> int:
        return int(self.root_position.shape[0])

    @property
    def duration(self) -> float:
        return self.frames / self.fps


def smooth_like_encoder(x: torch.Tensor, fps: float) -> torch.Tensor:
    """``scipy.ndimage.gaussian_filter1d(x, SMOOTH_S * fps, axis=0, mode="nearest")`` in torch."""
    sigma = SMOOTH_S * fps
    radius = int(4.0 * sigma + 0.5)
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel = torch.as_tensor(taps / taps.sum(), dtype=x.dtype)
    flat = x.reshape(x.shape[0], -1).T[:, None, :]  # (C, 1, F)
    padded = torch.cat(
        [flat[..., :1].expand(-1, -1, radius), flat, flat[..., -1:].expand(-1, -1, radius)], -1
    )
    out = torch.nn.functional.conv1d(padded, kernel.flip(0)[None, None])
    return out[:, 0].T.reshape(x.shape)


def encoder_signals(sk: Skeleton, joints: torch.Tensor, fps: float) -> dict[str, torch.Tensor]:
    """Tension, momentum and stability ``(F,)`` of world joints ``(F, J, 3)`` as the encoder
    computes them (after its low-pass)."""
    smooth = smooth_like_encoder(joints, fps)
    velocity = time_derivative(smooth.reshape(smooth.shape[0], -1), fps).reshape(smooth.shape)
    return {
        "tension": tension_of(sk, smooth),
        "momentum": 0.5 * (velocity**2).sum(-1).mean(1),
        "stability": stability_of(support_distance(smooth, sk.lower)),
    }


def _bounce(sk: Skeleton, phase: np.ndarray) -> np.ndarray:
    """``(F, R, 3)`` the beat loop: zero speed on each beat, fastest half-way."""
    theta = 2 * np.pi * phase - np.sin(2 * np.pi * phase)
    out = np.zeros((phase.size, sk.rotating.size, 3))
    slot = {sk.names[j]: i for i, j in enumerate(sk.rotating)}
    for name, amplitude in BOUNCE_JOINTS.items():
        out[:, slot[name], 0] = amplitude * (np.cos(theta) - 1.0)
        out[:, slot[name], 2] = amplitude * np.sin(theta) * (1 if name.startswith("Left") else -1)
    return out


def matched_start(prior: PosePrior, z: np.ndarray) -> np.ndarray:
    """``(F, R, 3)`` the prior's nearest pose per frame by tension and support distance,
    smoothed over time, with the phase-driven bounce added."""
    stab = np.clip(z[:, MotionDim.STABILITY], 1e-3, 1.0)
    d = STABILITY_SCALE_M * np.sqrt(1.0 / stab - 1.0)
    cost = ((prior.tension[None] - z[:, MotionDim.TENSION, None]) / 0.03) ** 2
    cost += ((prior.support[None] - d[:, None]) / 0.05) ** 2
    poses = prior.poses[np.argmin(cost, axis=1)]
    poses = gaussian_filter1d(poses, INIT_SMOOTH_FRAMES, axis=0, mode="nearest")
    return poses + _bounce(prior.skeleton, z[:, MotionDim.PHASE].astype(np.float64))


def _targets(z: np.ndarray) -> dict[str, torch.Tensor]:
    cols = {
        "tension": MotionDim.TENSION,
        "momentum": MotionDim.MOMENTUM,
        "stability": MotionDim.STABILITY,
    }
    return {k: torch.as_tensor(z[:, c], dtype=torch.float32) for k, c in cols.items()}


def _loss(
    prior: PosePrior,
    local: torch.Tensor,
    start: torch.Tensor,
    joints: torch.Tensor,
    targets: dict[str, torch.Tensor],
    fps: float,
) -> torch.Tensor:
    sk = prior.skeleton
    got = encoder_signals(sk, joints, fps)
    floor = {"tension": 0.05, "momentum": 0.01, "stability": 0.05}
    fit = sum(
        (((got[k] - t) / torch.clamp(t.abs(), min=floor[k])) ** 2).mean()
        for k, t in targets.items()
    )
    feet = joints[:, torch.as_tensor(sk.lower), 1]  # (F, K)
    below = (torch.relu(-feet) / 0.01) ** 2
    lowest = -0.01 * torch.logsumexp(-feet / 0.01, dim=1)  # soft minimum
    contact = targets["stability"] * (lowest / 0.02) ** 2
    low = torch.as_tensor(prior.low, dtype=local.dtype)
    high = torch.as_tensor(prior.high, dtype=local.dtype)
    limits = ((torch.relu(local - high) + torch.relu(low - local)) / 0.05) ** 2
    jerk = (
        ((local[2:] - 2 * local[1:-1] + local[:-2]) / 0.02) ** 2
        if local.shape[0] > 2
        else local[:0]
    )
    w = WEIGHTS
    return (
        w["targets"] * fit
        + w["floor"] * below.mean()
        + w["contact"] * contact.mean()
        + w["limits"] * limits.mean()
        + w["smooth"] * jerk.mean()
        + w["prior"] * (((local - start) / 0.5) ** 2).mean()
    )


def root_of(prior: PosePrior, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root position ``(F, 3)`` (floor at y = 0) and unit quaternion ``(F, 4)`` of a latent."""
    position = z[:, MotionDim.POSITION] + np.array([0.0, prior.hip_height, 0.0])
    q = z[:, MotionDim.QUATERNION]
    return position, q / np.linalg.norm(q, axis=1, keepdims=True)


def decode_motion(
    z: np.ndarray,
    fps: float,
    *,
    source: str = "<latent>",
    steps: int = SOLVE_STEPS,
    prior: PosePrior | None = None,
) -> DecodedMotion:
    """Decode a ``(F, 25)`` latent at ``fps`` into an animated CMU skeleton (see the module)."""
    z = check_latent(z, source)
    fps = check_fps(fps, source)
    prior = prior or load_prior()
    sk = prior.skeleton
    position, quat = root_of(prior, z)
    rot = Rotation.from_quat(quat, scalar_first=True).as_matrix()
    threads = torch.get_num_threads()
    torch.set_num_threads(SOLVE_THREADS)
    try:
        local = _solve(prior, z, position, rot, fps, steps)
    finally:
        torch.set_num_threads(threads)
    joints = fk_numpy(sk, position, rot, local)
    return DecodedMotion(sk, fps, position, quat, local, joints)


def _solve(
    prior: PosePrior, z: np.ndarray, position: np.ndarray, rot: np.ndarray, fps: float, steps: int
) -> np.ndarray:
    """``(F, R, 3)`` local rotations: Adam (float32) on :func:`_loss` from the matched start."""
    sk = prior.skeleton
    root_pos = torch.as_tensor(position, dtype=torch.float32)
    root_rot = torch.as_tensor(rot, dtype=torch.float32)
    start = torch.as_tensor(matched_start(prior, z), dtype=torch.float32)
    local = start.clone().requires_grad_(True)
    targets = _targets(z)
    first, second = torch.zeros_like(start), torch.zeros_like(start)
    for step in range(1, steps + 1):  # Adam by hand: torch.optim's import costs seconds
        loss = _loss(prior, local, start, fk_torch(sk, root_pos, root_rot, local), targets, fps)
        (grad,) = torch.autograd.grad(loss, [local])
        first.mul_(ADAM_BETAS[0]).add_(grad, alpha=1 - ADAM_BETAS[0])
        second.mul_(ADAM_BETAS[1]).addcmul_(grad, grad, value=1 - ADAM_BETAS[1])
        m_hat = first / (1 - ADAM_BETAS[0] ** step)
        v_hat = second / (1 - ADAM_BETAS[1] ** step)
        with torch.no_grad():
            local -= LEARNING_RATE * m_hat / (v_hat.sqrt() + 1e-8)
    return local.detach().numpy().astype(np.float64)
