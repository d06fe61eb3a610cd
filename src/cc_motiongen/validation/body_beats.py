"""The beat as a viewer sees it, and the feet: measures of a body's joint paths.

Everything here reads world joint positions ``(F, J, 3)`` in metres, y up, the floor at y = 0
(a decoded skeleton, or capture after forward kinematics), so the measures are the same for any
skeleton once its joints are picked (``render.smpl.smpl24_joints`` picks SMPL's 24 from the CMU
skeleton). Times are seconds: frame ``i`` is at ``i / fps``.

* **Kinematic beats** (Kim et al., "Rhythmic motion synthesis based on motion beat analysis",
  SIGGRAPH 2003; AIST++, Li et al. 2021; Bailando, Siyao et al. 2022): the local minima of the
  mean joint speed after a Gaussian of 5 frames at 60 fps (``data/motion_beats.py``, the one
  definition, which the decoder's database counts its capture's beats by too): a hit, a stop,
  a change of direction. The latent's own BAS (``beats.bas_batch``) uses the same rule on the
  root's speed.
* **Body BAS**: ``mean exp(-d^2 / 2 sigma^2)`` over the music's beats to the nearest kinematic
  beat (``music_to_motion``, Bailando) and over the kinematic beats to the nearest music beat
  (``motion_to_music``, AIST++'s BeatAlign), ``beats.beat_alignment_score``.
* **Chance level**: the mean ``music_to_motion`` score of the same kinematic beats shifted
  circularly (modulo the clip) by ``CHANCE_SHIFTS`` seeded uniform offsets: what beats of the
  same density would score by luck.
* **PFC** (Tseng et al., "EDGE: Editable Dance Generation from Music", CVPR 2023): mean over
  frames of ``min(|Δ ankle_L|, |Δ toe_L|) x min(|Δ ankle_R|, |Δ toe_R|) x |a_root| / max|a_root|``
  (horizontal per-frame displacements in metres at 30 fps; the root's acceleration with its
  downward part cut to 0), times ``PFC_SCALE`` = 10^4 as EDGE prints it. A body always resting
  on one still foot scores 0.
* **Foot skate ratio** (the contact test of Lodge, Li et al., CVPR 2024): a foot is in contact on
  frames where its ankle is within ``CONTACT_ANKLE_M`` and its toe within ``CONTACT_TOE_M`` of the
  floor; a contact frame slides when the toe moves more than ``SKATE_STEP_M`` horizontally to the
  next frame at 30 fps. The ratio is sliding contact frames over contact frames (both feet).
* **Jitter**: the mean second difference (m/s^2 at 30 fps) of what a Gaussian of 2 frames
  leaves of the joint paths, the high-frequency shake a viewer sees; **segment angles** (the
  head against the upper torso) and **floor penetration** (how far the lowest joint sinks
  below y = 0).
* **The decoder's body figures** (``measure_body``, joints found by CMU name, ``Head_end`` the
  Head's end site): the skate ratio and the toes' mean speed in contact, the head against the
  upper torso (p95, max), the median wrist distance, the share of frames with a wrist above its
  shoulder, jitter, the hips' median horizontal speed and turn rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from cc_motiongen.data.motion_beats import (
    body_kinematic_beats,
    check_fps,
    check_joints,
    mean_joint_speed,
)
from cc_motiongen.errors import ShapeError
from cc_motiongen.validation.beats import (
    beat_alignment_score,
    check_times,
    gaussian_match,
    nearest_distance,
)

__all__ = [
    "BodyBeats",
    "BodyMeasures",
    "FootSkate",
    "at_foot_rate",
    "body_beats",
    "body_kinematic_beats",
    "chance_level",
    "check_joints",
    "floor_penetration",
    "foot_skate",
    "jitter",
    "mean_joint_speed",
    "measure_body",
    "physical_foot_contact",
    "segment_angles",
]

CHANCE_SHIFTS = 1000
CHANCE_SEED = 0
BODY_SIGMA_S = 0.05  # Bailando/AIST++: 3 frames at 60 fps
FOOT_FPS = 30.0  # EDGE's PFC and Lodge's contact test are stated per frame at 30 fps
PFC_SCALE = 1.0e4
CONTACT_ANKLE_M = 0.08
CONTACT_TOE_M = 0.05
SKATE_STEP_M = 0.01
UP = 1
HORIZONTAL = (0, 2)
JITTER_SMOOTH_FRAMES = 2.0


@dataclass(frozen=True)
class BodyBeats:
    """A body's beat figures against one list of music beats, sigma stated."""

    music_to_motion: float
    motion_to_music: float
    chance: float  # the random-shift level of music_to_motion
    beats_per_s: float  # how dense the kinematic beats are
    sigma_s: float


def chance_level(
    motion_beats: np.ndarray,
    music_beats: np.ndarray,
    duration: float,
    sigma: float,
    *,
    shifts: int = CHANCE_SHIFTS,
    seed: int = CHANCE_SEED,
) -> float:
    """Mean music-to-motion BAS of ``motion_beats`` shifted circularly by random offsets."""
    motion = check_times(motion_beats, "motion_beats")
    music = check_times(music_beats, "music_beats")
    if motion.size == 0 or music.size == 0 or duration <= 0:
        return 0.0
    offsets = np.random.default_rng(seed).uniform(0.0, duration, shifts)
    # shifting the motion beats by +o is shifting the music beats by -o, modulo the clip
    query = np.mod(music[None, :] - offsets[:, None], duration).ravel()  # (S * B,)
    ring = np.concatenate([motion - duration, motion, motion + duration])
    return float(gaussian_match(nearest_distance(query, ring), sigma).mean())


def body_beats(
    joints: np.ndarray, fps: float, music_beats: np.ndarray, sigma: float = BODY_SIGMA_S
) -> BodyBeats:
    """Both BAS directions, the chance level and the beat density of a body's motion."""
    joints = check_joints(joints)
    fps = check_fps(fps)
    duration = joints.shape[0] / fps
    music = check_times(music_beats, "music_beats")
    music = music[(music >= 0) & (music <= (joints.shape[0] - 0.5) / fps)]
    kinematic = body_kinematic_beats(joints, fps)
    return BodyBeats(
        music_to_motion=beat_alignment_score(kinematic, music, sigma, "music_to_motion"),
        motion_to_music=beat_alignment_score(kinematic, music, sigma, "motion_to_music"),
        chance=chance_level(kinematic, music, duration, sigma),
        beats_per_s=kinematic.size / duration,
        sigma_s=float(sigma),
    )


# ---------------------------------------------------------------- the feet


def at_foot_rate(joints: np.ndarray, fps: float) -> np.ndarray:
    """Joint paths resampled (linearly) to ``FOOT_FPS``, where the foot measures are stated."""
    joints = check_joints(joints)
    fps = check_fps(fps)
    if abs(fps - FOOT_FPS) < 1e-9:
        return joints
    src = np.arange(joints.shape[0]) / fps
    dst = np.arange(0.0, src[-1] + 1e-9, 1.0 / FOOT_FPS)
    flat = joints.reshape(joints.shape[0], -1)
    out = np.stack([np.interp(dst, src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(dst.size, *joints.shape[1:])


def physical_foot_contact(
    joints: np.ndarray, fps: float, root: int, ankles: tuple[int, int], toes: tuple[int, int]
) -> float:
    """EDGE's PFC (module docstring) of ``(F, J, 3)``; ``ankles``/``toes`` are (left, right)."""
    p = at_foot_rate(joints, fps)
    if p.shape[0] < 3:
        raise ShapeError("PFC needs three frames at 30 fps", key="joints", found=p.shape)
    dt = 1.0 / FOOT_FPS
    root_v = np.diff(p[:, root], axis=0) / dt
    root_a = np.diff(root_v, axis=0) / dt  # (F - 2, 3)
    root_a[:, UP] = np.maximum(root_a[:, UP], 0.0)
    accel = np.linalg.norm(root_a, axis=1)
    scale = float(accel.max())
    if scale <= 0:
        return 0.0
    feet = p[:, [ankles[0], toes[0], ankles[1], toes[1]]][..., list(HORIZONTAL)]  # (F, 4, 2)
    step = np.linalg.norm(feet[2:] - feet[1:-1], axis=-1)  # (F - 2, 4) metres per frame
    left, right = np.minimum(step[:, 0], step[:, 1]), np.minimum(step[:, 2], step[:, 3])
    return float(np.mean(left * right * accel / scale) * PFC_SCALE)


@dataclass(frozen=True)
class FootSkate:
    """Lodge's contact test: contact frames (both feet counted) and how many of them slide."""

    contact_frames: int
    sliding_frames: int

    @property
    def ratio(self) -> float:
        return self.sliding_frames / self.contact_frames if self.contact_frames else 0.0


def foot_skate(
    joints: np.ndarray, fps: float, ankles: tuple[int, int], toes: tuple[int, int]
) -> FootSkate:
    """Contact and sliding frames of both feet (module docstring), at 30 fps."""
    p = at_foot_rate(joints, fps)
    contact = sliding = 0
    for ankle, toe in zip(ankles, toes, strict=True):
        down = (p[:-1, ankle, UP] < CONTACT_ANKLE_M) & (p[:-1, toe, UP] < CONTACT_TOE_M)
        step = np.linalg.norm(np.diff(p[:, toe][:, list(HORIZONTAL)], axis=0), axis=1)
        contact += int(down.sum())
        sliding += int((down & (step > SKATE_STEP_M)).sum())
    return FootSkate(contact, sliding)


# ---------------------------------------------------------------- pose and smoothness


def jitter(joints: np.ndarray, fps: float, smooth_frames: float = JITTER_SMOOTH_FRAMES) -> float:
    """High-frequency jitter, m/s^2 at 30 fps: the mean over joints and frames of the second
    difference of what a Gaussian of ``smooth_frames`` leaves (``p - G * p``), times fps^2."""
    p = at_foot_rate(joints, fps)
    residual = p - gaussian_filter1d(p, smooth_frames, axis=0, mode="nearest")
    second = np.diff(residual, n=2, axis=0) * FOOT_FPS**2
    return float(np.linalg.norm(second, axis=-1).mean())


def segment_angles(joints: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> np.ndarray:
    """``(F,)`` degrees between segment ``a`` (from, to) and segment ``b`` at every frame (e.g.
    the head, Head -> its end site, against the upper torso, Chest -> Neck)."""
    p = check_joints(joints, 1)
    u, v = p[:, a[1]] - p[:, a[0]], p[:, b[1]] - p[:, b[0]]
    cos = np.sum(u * v, axis=1) / np.maximum(
        np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-12
    )
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def floor_penetration(joints: np.ndarray) -> float:
    """Metres the lowest joint goes below the floor (y = 0) at worst; 0 when never."""
    return float(max(0.0, -check_joints(joints, 1)[..., UP].min()))


# ---------------------------------------------------------------- a CMU body's figures


@dataclass(frozen=True)
class BodyMeasures:
    """What a viewer sees of a decoded CMU body that the latent's figures do not say."""

    sliding: float  # Lodge's skate ratio: sliding share of contact frames
    contact_speed: float  # m/s, toes' mean horizontal speed on contact frames (at 30 fps)
    head_p95: float  # degrees, head against the upper torso
    head_max: float
    wrist_distance: float  # m, median
    hands_up: float  # share of frames with a wrist above its shoulder
    jitter: float  # m/s^2
    hip_speed: float  # m/s, median horizontal
    turn_rate: float  # deg/s, median |d heading / dt|


def _named(names: list[str] | tuple[str, ...], *wanted: str) -> tuple[int, ...]:
    missing = [n for n in wanted if n not in names]
    if missing:
        raise ShapeError("joints missing from the skeleton", key="names", expected=missing)
    return tuple(list(names).index(n) for n in wanted)


def head_angle(joints: np.ndarray, names: list[str] | tuple[str, ...]) -> np.ndarray:
    """``(F,)`` degrees between the upper torso (Chest -> Neck) and the head (Head -> its end)."""
    chest, neck, head, end = _named(names, "Chest", "Neck", "Head", "Head_end")
    return segment_angles(joints, (head, end), (chest, neck))


def contact_speed(
    joints: np.ndarray, fps: float, ankles: tuple[int, int], toes: tuple[int, int]
) -> float:
    """Mean horizontal toe speed (m/s) over the contact frames of Lodge's test, at 30 fps."""
    p = at_foot_rate(joints, fps)
    speeds = []
    for ankle, toe in zip(ankles, toes, strict=True):
        down = (p[:-1, ankle, UP] < CONTACT_ANKLE_M) & (p[:-1, toe, UP] < CONTACT_TOE_M)
        step = np.linalg.norm(np.diff(p[:, toe][:, list(HORIZONTAL)], axis=0), axis=1)
        speeds.append(step[down] * FOOT_FPS)
    joined = np.concatenate(speeds)
    return float(joined.mean()) if joined.size else 0.0


def hips(joints: np.ndarray, names: list[str] | tuple[str, ...], fps: float) -> tuple[float, float]:
    """(median horizontal hip speed m/s, median turn rate deg/s; heading from the hip line)."""
    left, right = _named(names, "LeftHip", "RightHip")
    root = joints[:, 0]
    speed = np.linalg.norm(np.gradient(root[:, list(HORIZONTAL)], axis=0), axis=1) * fps
    side = joints[:, left] - joints[:, right]
    heading = np.unwrap(np.arctan2(-side[:, 2], side[:, 0]))
    turn = np.abs(np.gradient(heading)) * fps
    return float(np.median(speed)), float(np.degrees(np.median(turn)))


def measure_body(
    joints: np.ndarray, names: list[str] | tuple[str, ...], fps: float
) -> BodyMeasures:
    """Every figure of a CMU body (joints ``(F, J, 3)`` named ``names``) at ``fps``."""
    joints = check_joints(joints)
    left_ankle, right_ankle, left_toe, right_toe = _named(
        names, "LeftAnkle", "RightAnkle", "LeftToe", "RightToe"
    )
    ankles, toes = (left_ankle, right_ankle), (left_toe, right_toe)
    lw, rw, ls, rs = (
        joints[:, k]
        for k in _named(names, "LeftWrist", "RightWrist", "LeftShoulder", "RightShoulder")
    )
    up = (lw[:, UP] > ls[:, UP]) | (rw[:, UP] > rs[:, UP])
    head = head_angle(joints, names)
    speed, turn = hips(joints, names, fps)
    return BodyMeasures(
        sliding=foot_skate(joints, fps, ankles, toes).ratio,
        contact_speed=contact_speed(joints, fps, ankles, toes),
        head_p95=float(np.percentile(head, 95)),
        head_max=float(head.max()),
        wrist_distance=float(np.median(np.linalg.norm(lw - rw, axis=1))),
        hands_up=float(up.mean()),
        jitter=jitter(joints, fps),
        hip_speed=speed,
        turn_rate=turn,
    )
