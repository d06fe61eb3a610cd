"""The decoder: a ``(F, 25)`` motion latent -> an animated CMU skeleton, by motion matching on
dance capture (Clavet 2016; Holden et al., Learned Motion Matching, 2020; ChoreoMaster, Chen et
al. 2021, for beat-aligned segments of dance capture).

What the **latent decides**: the root's horizontal path and its heading (yaw), exactly, frame by
frame; and, through the matching, which capture plays: its root speed and turning in the body's
frame, the next second of its path and facing, tension, momentum, stability, curvature and the
position within the beat. What the **decoder chooses**: the pose (every joint below the root,
the root's height and its tilt) from the capture (``assets/motion_database.npz``), so limbs,
head and hands are a dancer's:

1. **match** (``matching.py``): every half beat, the capture frame whose features best match the
   latent's (continuing costs nothing; a switch must beat it by a margin), each segment
   time-warped within 0.8-1.25x so its kinematic beats fall on the latent's beats;
2. **blend**: a switch cross-fades the old segment into the new (quaternions, 0.25 s);
3. **limits**: every joint's swing and twist kept inside the ranges fitted on the capture;
4. **root**: the latent's horizontal position and heading with the capture's height and tilt;
   the waist turns back the heading's fast part (a hip swivel), so the torso keeps a steady
   facing. The BVH's root joint carries the latent's whole orientation; the root's children
   (waist and hip joints, at the root's position) take the difference to the body's tilt;
5. **feet** (``ik.py``): planted feet locked by two-bone leg IK, pivoting about the ball; the
   hips drop by at most 3 cm where a leg would over-stretch.

No optimiser touches the pose, so nothing can fold a limb or throw a head. Bone lengths cannot
change: the pose is joint rotations on fixed offsets.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cc_motiongen.render import quat
from cc_motiongen.render.checks import check_fps, check_latent
from cc_motiongen.render.database import MotionDatabase, load_database
from cc_motiongen.render.ik import lock_feet
from cc_motiongen.render.match_features import root_yaw
from cc_motiongen.render.matching import Schedule, match
from cc_motiongen.render.skeleton import Skeleton, cmu, fk_matrices
from cc_motiongen.types import FramesAtRate, MotionDim

TORSO_SMOOTH_S = 0.1


@dataclass(frozen=True)
class DecodeStats:
    """What the decoder did: searches, switches, and how often the feet needed help."""

    searches: int
    switches: int
    height_dropped: float  # share of frames whose hips were lowered for a leg
    max_drop_m: float  # the most they were lowered (at most ik.MAX_DROP_M)
    out_of_reach: float  # share of foot-frames a locked ankle could not be reached
    locked: float  # share of foot-frames locked
    mean_warp: float  # mean playback rate


@dataclass(frozen=True)
class DecodedMotion(FramesAtRate):
    """An animated skeleton: root (world, metres, floor at y = 0) and local joint rotations."""

    skeleton: Skeleton
    fps: float
    root_position: np.ndarray  # (F, 3) metres
    root_quaternion: np.ndarray  # (F, 4) (w, x, y, z)
    local: np.ndarray  # (F, R, 3) rotation vectors of the rotating joints, radians
    joints: np.ndarray  # (F, J, 3) world positions of every joint and end site, metres
    stats: DecodeStats | None = None
    foot_lock: np.ndarray | None = None  # (F, 2) left/right foot's lock weight (1: planted)

    @property
    def frames(self) -> int:
        return int(self.root_position.shape[0])


def sample(db: MotionDatabase, values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Per-frame database quaternions ``values (N, ..., 4)`` at fractional indices ``(F,)``
    (normalised blend of the two neighbours in the same take)."""
    i0 = np.floor(index).astype(int)
    i1 = np.minimum(i0 + 1, db.take_end[i0])
    t = (index - i0).reshape((-1,) + (1,) * (values.ndim - 2))
    t = np.broadcast_to(t, values[i0].shape[:-1])
    return quat.nlerp(values[i0], values[i1], t)


def _linear(db: MotionDatabase, values: np.ndarray, index: np.ndarray) -> np.ndarray:
    i0 = np.floor(index).astype(int)
    i1 = np.minimum(i0 + 1, db.take_end[i0])
    t = index - i0
    return values[i0] * (1 - t) + values[i1] * t


def _pose(db: MotionDatabase, s: Schedule) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The blended local quaternions ``(F, R, 4)``, root tilt ``(F, 4)`` and hip height
    ``(F,)`` of a schedule."""
    local = sample(db, db.local, s.current)
    tilt = sample(db, db.root_tilt, s.current)
    height = _linear(db, db.root_height, s.current)
    blend = s.weight < 1
    if blend.any():
        w = s.weight[blend]
        prev = s.previous[blend]
        local[blend] = quat.nlerp(
            sample(db, db.local, prev),
            local[blend],
            np.broadcast_to(w[:, None], local[blend].shape[:-1]),
        )
        tilt[blend] = quat.nlerp(sample(db, db.root_tilt, prev), tilt[blend], w)
        height[blend] = _linear(db, db.root_height, prev) * (1 - w) + height[blend] * w
    tilt = quat.mul(quat.from_yaw(-quat.heading(tilt)), tilt)  # a blend may turn it: heading 0
    return local, tilt, height


def steady_torso(
    sk: Skeleton, local: np.ndarray, root_q: np.ndarray, yaw: np.ndarray, fps: float
) -> np.ndarray:
    """The waist turns back the root's fast yaw (what a Gaussian of ``TORSO_SMOOTH_S`` leaves),
    so the hips swivel as the latent says while chest, arms and head keep a steady facing."""
    from scipy.ndimage import gaussian_filter1d

    fast = yaw - gaussian_filter1d(yaw, TORSO_SMOOTH_S * fps, mode="nearest")
    turn = quat.from_yaw(-fast)  # about the world vertical
    in_root = quat.mul(quat.mul(quat.conj(root_q), turn), root_q)
    out = local.copy()
    waist = sk.slot["lowerback"]
    out[:, waist] = quat.mul(in_root, local[:, waist])
    return out


def carry_root(
    sk: Skeleton, local: np.ndarray, latent_q: np.ndarray, body_q: np.ndarray
) -> np.ndarray:
    """Local rotations ``(F, R, 4)`` for a root that carries the latent's own orientation: the
    root's children (the waist and the two hip joints, all at the root's position) take the
    difference to the body's root (the latent's heading with the capture's tilt), so every
    joint below lands where it did."""
    diff = quat.mul(quat.conj(latent_q), body_q)
    out = local.copy()
    for j in np.flatnonzero(sk.parents == 0):
        if not sk.end_site[j]:
            slot = sk.slot[sk.names[j]]
            out[:, slot] = quat.mul(diff, local[:, slot])
    return out


def decode_motion(
    z: np.ndarray,
    fps: float,
    *,
    source: str = "<latent>",
    database: MotionDatabase | None = None,
    exclude: tuple[str, ...] = (),
) -> DecodedMotion:
    """Decode a ``(F, 25)`` latent at ``fps`` into an animated CMU skeleton (see the module);
    ``exclude`` names database takes (and their mirrors) not to draw on."""
    z = check_latent(z, source)
    fps = check_fps(fps, source)
    db = database or load_database()
    sk = cmu()
    schedule = match(db, z, fps, exclude)
    local, tilt, height = _pose(db, schedule)
    local = quat.clamp_swing_twist(
        local, db.twist_axis[None], db.limits[:, 0], db.limits[:, 1], db.limits[:, 2]
    )
    yaw = root_yaw(z)
    root_q = quat.mul(quat.from_yaw(yaw), tilt)
    local = steady_torso(sk, local, root_q, yaw, fps)
    position = np.column_stack(
        [z[:, MotionDim.POSITION][:, 0], height, z[:, MotionDim.POSITION][:, 2]]
    )
    index = np.where(schedule.weight >= 0.5, schedule.current, schedule.previous)
    contact = db.contact[np.round(index).astype(int)]
    lock = lock_feet(sk, position, quat.to_matrix(root_q), quat.to_matrix(local), contact, fps)
    latent_q = quat.normalize(z[:, MotionDim.QUATERNION])
    local_out = carry_root(sk, quat.from_matrix(lock.local), latent_q, root_q)
    joints, _ = fk_matrices(
        sk, lock.root_position, quat.to_matrix(latent_q), quat.to_matrix(local_out)
    )
    rotvec = quat.to_rotvec(local_out)
    stats = DecodeStats(
        searches=schedule.searches,
        switches=schedule.switches,
        height_dropped=float(np.mean(lock.drop > 1e-4)),
        max_drop_m=float(max(lock.drop.max(), 0.0)),
        out_of_reach=lock.out_of_reach / (2 * z.shape[0]),
        locked=float(np.mean(lock.locked > 0.999)),
        mean_warp=float(schedule.warp.mean()),
    )
    return DecodedMotion(sk, fps, lock.root_position, latent_q, rotvec, joints, stats, lock.locked)


def decode_generation(out: str | Path) -> tuple[DecodedMotion, Path | None]:
    """The decoded ``best.npy`` of a generation folder at its fps, and its music (None when the
    folder was generated from stored features)."""
    from cc_motiongen.output.folder import BEST_NAME, RESULT_NAME, load_generation

    out = Path(out)
    data = load_generation(out)
    fps = check_fps(data.fps, str(out / RESULT_NAME))
    motion = decode_motion(data.best, fps, source=str(out / BEST_NAME))
    audio = data.input.audio
    return motion, Path(audio) if audio else None
