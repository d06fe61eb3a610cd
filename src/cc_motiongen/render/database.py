"""The decoder's motion database (``assets/motion_database.npz``): dance capture on the CMU
skeleton at 30 fps, each take and its mirror, with everything motion matching needs per frame.

Per frame n of N (takes back to back, ``take_start`` gives their bounds):

* ``local (N, R, 4)`` float16 the rotating joints' local quaternions (w, x, y, z);
* ``root_height (N,)`` the hips above the floor (the take's floor: the 5th percentile of its
  lowest foot joint), ``root_tilt (N, 4)`` the root's rotation with its heading removed;
* ``contact (N, 2)`` left/right foot on the floor (toe height and speed, with hysteresis);
* ``beat_count (N,)`` the take's kinematic beats counted (0 on its first, linear between):
  the minima of its mean joint speed over SMPL's 24 joints by ``data/motion_beats.py``, the
  rule the body measures score a decoded body by, so the beats the decoder's time warp places
  are the speed minima a viewer sees (not the encoder's phase, whose beats are sparser);
* ``latent (N, 19)`` and ``pose (N, 13)`` the matching features (``match_features.py``) with
  the mean and std that standardise them;
* ``limits (R, 3)`` per joint its swing limit and twist range (radians, fitted on the capture),
  ``twist_axis (R, 3)`` the bone it twists about.

Built by ``scripts/build_motion_database.py`` from ``../shared/data``; the sha256 of the file is
recorded beside it (``motion_database.sha256``) and checked on load, so a missing or damaged
asset is a clear error naming it, never a silent fallback.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cc_motiongen.errors import DataError
from cc_motiongen.render import quat
from cc_motiongen.render.match_features import latent_features, pose_features
from cc_motiongen.render.skeleton import Skeleton, cmu, fk_matrices

if TYPE_CHECKING:  # building needs the encoder; decoding does not (it imports fast)
    from cc_motiongen.data.bvh import BvhTake

DATABASE_NAME = "motion_database.npz"
CHECKSUM_NAME = "motion_database.sha256"
FPS = 30.0
FEET = (("LeftAnkle", "LeftToe"), ("RightAnkle", "RightToe"))
CONTACT_ON = (0.05, 0.5)  # toe height (m) and horizontal speed (m/s) to touch down
CONTACT_OFF = (0.07, 0.9)  # either beyond: lift off
MIN_CONTACT_FRAMES = 3
LIMIT_PERCENTILE = 99.5
LIMIT_MARGIN = np.radians(5.0)
PACE_S = 1.5  # a frame's beat pace is read over this much of its take ahead


@dataclass(frozen=True)
class MotionDatabase:
    fps: float
    take_names: tuple[str, ...]  # (T,)
    take_start: np.ndarray  # (T + 1,) int
    local: np.ndarray  # (N, R, 4) float
    root_height: np.ndarray  # (N,)
    root_tilt: np.ndarray  # (N, 4)
    contact: np.ndarray  # (N, 2) bool
    beat_count: np.ndarray  # (N,)
    latent: np.ndarray  # (N, 19) raw features
    pose: np.ndarray  # (N, 13)
    mean: np.ndarray  # (32,)
    std: np.ndarray  # (32,)
    limits: np.ndarray  # (R, 3) swing max, twist low, twist high
    twist_axis: np.ndarray  # (R, 3)

    @property
    def frames(self) -> int:
        return int(self.local.shape[0])

    @cached_property
    def take_of(self) -> np.ndarray:
        """``(N,)`` each frame's take index."""
        return np.repeat(np.arange(len(self.take_names)), np.diff(self.take_start))

    @cached_property
    def take_end(self) -> np.ndarray:
        """``(N,)`` the index of each frame's take's last frame."""
        return self.take_start[1:][self.take_of] - 1

    @cached_property
    def beat_pace(self) -> np.ndarray:
        """``(N,)`` the capture's kinematic beats per second over the next ``PACE_S`` of its
        take (what a time warp must bring to the latent's tempo)."""
        n = np.arange(self.frames)
        end = np.minimum(self.take_end, n + round(PACE_S * self.fps))
        return (self.beat_count[end] - self.beat_count) * self.fps / np.maximum(end - n, 1)

    @cached_property
    def standard(self) -> tuple[np.ndarray, np.ndarray]:
        """The standardised latent ``(N, 19)`` and pose ``(N, 13)`` features."""
        z = (np.concatenate([self.latent, self.pose], axis=1) - self.mean) / self.std
        return z[:, : self.latent.shape[1]], z[:, self.latent.shape[1] :]

    @cached_property
    def reach(self) -> tuple[np.ndarray, np.ndarray]:
        """``(19,)`` x 2: the 2nd and 98th percentile of each standardised latent feature."""
        lat = self.standard[0]
        return np.percentile(lat, 2, axis=0), np.percentile(lat, 98, axis=0)


# ---------------------------------------------------------------- building


@dataclass(frozen=True)
class TakeFrames:
    """One take on the CMU skeleton at the database rate, before it joins the database."""

    name: str
    root: np.ndarray  # (F, 3) world metres, floor at y = 0
    root_q: np.ndarray  # (F, 4)
    local: np.ndarray  # (F, R, 4)
    z: np.ndarray  # (F, 25) the encoder's latent of the take


def take_frames(name: str, take: BvhTake, unit_scale: float | None) -> TakeFrames:
    """A CMU-hierarchy take at 30 fps: its pose channels and its latent (the encoder's)."""
    from scipy.spatial.transform import Rotation

    from cc_motiongen.data.bvh import detect_unit_scale
    from cc_motiongen.data.latents import assemble_latent, phase_from_beats
    from cc_motiongen.data.mocap import phase_beats, take_signals

    sk = cmu()
    signals = take_signals(take, FPS, unit_scale)
    picks = np.minimum(
        np.round(signals.times / take.frame_time).astype(int), take.frames.shape[0] - 1
    )
    frames = take.frames[picks]
    scale = unit_scale or detect_unit_scale(take)
    col, rots, root = 0, [], np.zeros((picks.size, 3))
    for j, joint in enumerate(take.joints):
        if joint.end_site:
            continue
        angles = []
        for ch in joint.channels:
            if ch.lower().endswith("position"):
                root[:, "xyz".index(ch[0].lower())] = (
                    frames[:, col] + joint.offset["xyz".index(ch[0].lower())]
                ) * scale
            else:
                angles.append(frames[:, col])
            col += 1
        rots.append(Rotation.from_euler(sk.orders[j], np.stack(angles, 1), degrees=True))
    root_q = rots[0].as_quat(scalar_first=True)
    local = np.stack([r.as_quat(scalar_first=True) for r in rots[1:]], axis=1)
    pos, _ = fk_matrices(sk, root, quat.to_matrix(root_q), quat.to_matrix(local))
    feet = pos[:, [sk.index(n) for pair in FEET for n in pair]][..., 1]
    root[:, 1] -= np.percentile(feet.min(axis=1), 5)
    phase = phase_from_beats(signals.times, phase_beats(signals))
    z = assemble_latent(
        signals.position,
        signals.quaternion,
        signals.tension,
        signals.momentum,
        signals.stability,
        phase,
        FPS,
    )
    return TakeFrames(name, root, root_q, local, z)


def contacts(toe: np.ndarray, fps: float) -> np.ndarray:
    """``(F,)`` foot contact of a toe path ``(F, 3)``: on below the height and speed of
    ``CONTACT_ON``, off above either of ``CONTACT_OFF`` (hysteresis), runs shorter than
    ``MIN_CONTACT_FRAMES`` dropped."""
    from scipy.ndimage import gaussian_filter1d

    speed = np.linalg.norm(np.gradient(toe[:, [0, 2]], axis=0), axis=1) * fps
    speed = gaussian_filter1d(speed, 1.0)
    out = np.zeros(toe.shape[0], dtype=bool)
    on = False
    for i in range(toe.shape[0]):
        if on:
            on = toe[i, 1] < CONTACT_OFF[0] and speed[i] < CONTACT_OFF[1]
        else:
            on = toe[i, 1] < CONTACT_ON[0] and speed[i] < CONTACT_ON[1]
        out[i] = on
    edges = np.flatnonzero(np.diff(np.concatenate([[0], out.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a < MIN_CONTACT_FRAMES:
            out[a:b] = False
    return out


def bone_axes(sk: Skeleton) -> np.ndarray:
    """``(R, 3)`` each rotating joint's bone direction (to its first child with an offset)."""
    axes = np.tile([0.0, 1.0, 0.0], (sk.rotating.size, 1))
    for i, j in enumerate(sk.rotating):
        for c in np.flatnonzero(sk.parents == j):
            norm = np.linalg.norm(sk.offsets[c])
            if norm > 1e-6:
                axes[i] = sk.offsets[c] / norm
                break
    return axes


def capture_beat_count(sk: Skeleton, joints: np.ndarray) -> np.ndarray:
    """``(F,)`` a take's kinematic beats counted at its frames, from its world joints."""
    from cc_motiongen.data.motion_beats import beat_count, body_kinematic_beats
    from cc_motiongen.render.smpl import smpl24_joints

    beats = body_kinematic_beats(smpl24_joints(joints, sk), FPS)
    if beats.size < 2:
        raise DataError(
            "a capture take has fewer than two kinematic beats",
            key="beat_count",
            expected=">= 2",
            found=beats.size,
        )
    return beat_count(np.arange(joints.shape[0]) / FPS, beats)


def build_database(takes: list[TakeFrames]) -> MotionDatabase:
    """The database of these takes (each already mirrored as the caller wants)."""
    sk = cmu()
    lat, pose, contact, beats, tilt, height = [], [], [], [], [], []
    for t in takes:
        pos, _ = fk_matrices(sk, t.root, quat.to_matrix(t.root_q), quat.to_matrix(t.local))
        yaw = np.unwrap(quat.heading(t.root_q))
        ankles = pos[:, [sk.index("LeftAnkle"), sk.index("RightAnkle")]]
        lat.append(latent_features(t.z, FPS))
        pose.append(pose_features(t.root, yaw, ankles, FPS))
        contact.append(np.stack([contacts(pos[:, sk.index(toe)], FPS) for _, toe in FEET], 1))
        beats.append(capture_beat_count(sk, pos))
        tilt.append(quat.mul(quat.from_yaw(-quat.heading(t.root_q)), t.root_q))
        height.append(t.root[:, 1])
    local = np.concatenate([t.local for t in takes])
    feats = np.concatenate([np.concatenate(lat), np.concatenate(pose)], axis=1)
    axes = bone_axes(sk)
    swing, twist = quat.swing_twist(local, axes[None])
    limits = np.stack(
        [
            np.percentile(swing, LIMIT_PERCENTILE, axis=0) + LIMIT_MARGIN,
            np.percentile(twist, 100 - LIMIT_PERCENTILE, axis=0) - LIMIT_MARGIN,
            np.percentile(twist, LIMIT_PERCENTILE, axis=0) + LIMIT_MARGIN,
        ],
        axis=1,
    )
    return MotionDatabase(
        fps=FPS,
        take_names=tuple(t.name for t in takes),
        take_start=np.concatenate([[0], np.cumsum([t.local.shape[0] for t in takes])]),
        local=local,
        root_height=np.concatenate(height),
        root_tilt=np.concatenate(tilt),
        contact=np.concatenate(contact),
        beat_count=np.concatenate(beats),
        latent=np.concatenate(lat),
        pose=np.concatenate(pose),
        mean=feats.mean(axis=0),
        std=np.maximum(feats.std(axis=0), 1e-6),
        limits=limits,
        twist_axis=axes,
    )


# ---------------------------------------------------------------- the asset


def save_database(db: MotionDatabase) -> bytes:
    """The asset's bytes: a compressed npz of plain arrays (no pickle)."""
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        fps=np.float64(db.fps),
        take_names=np.array(db.take_names),
        take_start=db.take_start.astype(np.int64),
        local=db.local.astype(np.float16),
        root_height=db.root_height.astype(np.float32),
        root_tilt=db.root_tilt.astype(np.float16),
        contact=db.contact,
        beat_count=db.beat_count.astype(np.float32),
        latent=db.latent.astype(np.float32),
        pose=db.pose.astype(np.float32),
        mean=db.mean.astype(np.float32),
        std=db.std.astype(np.float32),
        limits=db.limits.astype(np.float32),
        twist_axis=db.twist_axis.astype(np.float32),
    )
    return buffer.getvalue()


def read_database(path: str | Path, sha256: str | None = None) -> MotionDatabase:
    """Read the asset; with ``sha256``, refuse a file whose checksum differs."""
    path = Path(path)
    if not path.is_file():
        raise DataError("the motion database is missing", file=path)
    data = path.read_bytes()
    if sha256 is not None:
        found = hashlib.sha256(data).hexdigest()
        if found != sha256:
            raise DataError(
                "the motion database is damaged (checksum differs); reinstall the package or "
                "rebuild it with scripts/build_motion_database.py",
                file=path,
                key="sha256",
                expected=sha256,
                found=found,
            )
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            f64 = {
                k: z[k].astype(np.float64)
                for k in z.files
                if k not in ("take_names", "contact", "take_start")
            }
            return MotionDatabase(
                fps=float(f64["fps"]),
                take_names=tuple(str(n) for n in z["take_names"]),
                take_start=z["take_start"].astype(np.int64),
                local=quat.normalize(f64["local"]),
                root_height=f64["root_height"],
                root_tilt=quat.normalize(f64["root_tilt"]),
                contact=z["contact"].astype(bool),
                beat_count=f64["beat_count"],
                latent=f64["latent"],
                pose=f64["pose"],
                mean=f64["mean"],
                std=f64["std"],
                limits=f64["limits"],
                twist_axis=f64["twist_axis"],
            )
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"the motion database is unreadable: {exc}", file=path) from exc


def asset_path(name: str) -> Path:
    ref = resources.files("cc_motiongen") / "assets" / name
    return Path(str(ref))


@lru_cache(maxsize=1)
def load_database() -> MotionDatabase:
    """The shipped database, its checksum checked against ``motion_database.sha256``."""
    recorded = asset_path(CHECKSUM_NAME)
    if not recorded.is_file():
        raise DataError("the motion database's checksum file is missing", file=recorded)
    sha = recorded.read_text(encoding="ascii").split()[0]
    return read_database(asset_path(DATABASE_NAME), sha)
