"""Body-space metrics of ``evaluate``: the returned motion decoded and measured as seen.

Every motion is decoded once (``render.decode.decode_motion``, cached by its bytes) to the CMU
skeleton, and measured on SMPL's 24 joints (``render.smpl``) by ``validation.body_beats``:

* per phrase: ``bas_body_music_to_motion`` (Bailando's direction, over the music's beats),
  ``bas_body_motion_to_music`` (AIST++'s BeatAlign, over the kinematic beats),
  ``bas_body_chance`` (the random-shift level of the first), ``bas_body_mismatched`` (the same
  body against another phrase's beats), ``kinematic_beats_per_s``, ``pfc`` (EDGE) and
  ``foot_skate_ratio`` (Lodge's contact test);
* per set: ``fid_k_body`` / ``fid_g_body`` and ``kid_k_body`` / ``kid_g_body`` of AIST++'s
  kinetic (72-d) and geometric (32-d) features (``evaluation.body_features``) on windows of
  ``WINDOW_S`` every ``HOP_S`` (so phrases of any length give rows of one length), z-scored by
  the reference's statistics (each std floored at the feature's resolution, ``STD_FLOORS``),
  against the decoded capture takes (the reference). A Fréchet
  distance needs about ``FID_MIN_RATIO`` x d rows; below that it is null ("cannot be
  estimated") and KID, unbiased at any n, is the figure to read.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from cc_motiongen.evaluation.body_features import geometric_features, kinetic_features
from cc_motiongen.evaluation.stats import (
    Estimate,
    bootstrap_statistic,
    frechet_distance,
    kernel_distance,
    member_rows,
)
from cc_motiongen.render.decode import DecodedMotion, decode_motion
from cc_motiongen.render.smpl import ANKLES, ROOT, TOES, smpl24_joints
from cc_motiongen.types import AudioCondition
from cc_motiongen.validation.body_beats import (
    body_beats,
    floor_penetration,
    foot_skate,
    physical_foot_contact,
    segment_angles,
)

WINDOW_S = 2.0
HOP_S = 1.0
FID_MIN_RATIO = 2
# the features' resolutions, floors of the reference's std: a feature the reference holds
# constant (a relation its windows never show) counts deviations in these units, not in 1e-12
STD_FLOORS = {
    "k": np.tile([1e-2, 1e-2, 1e-1], 24),  # m^2/s^2, m^2/s^2, m/s^2 per joint
    "g": np.full(32, 0.05),  # fractions of a window's frames (3 of 60)
}
BODY_SPACES = {"k": kinetic_features, "g": geometric_features}
HEAD_PERCENTILE = 95.0
BODY_MARGINS = {"foot_skate_ratio": 0.05, "head_angle_p95": 10.0, "floor_penetration": 0.01}
TORSO = ("Chest", "Neck")
HEAD = ("Head", "Head_end")
BODY_PHRASE_KEYS = (
    "bas_body_music_to_motion",
    "bas_body_motion_to_music",
    "bas_body_chance",
    "bas_body_mismatched",
    "kinematic_beats_per_s",
    "pfc",
    "foot_skate_ratio",
)
BODY_SET_KEYS = tuple(f"{kind}_{space}_body" for space in BODY_SPACES for kind in ("fid", "kid"))


@dataclass
class BodyDecoder:
    """Decodes latents once each (a cache keyed by their bytes) at ``fps``."""

    fps: float
    decode: Callable[[np.ndarray, float], DecodedMotion] = decode_motion
    cache: dict[bytes, DecodedMotion] = field(default_factory=dict)

    def decoded(self, motion: np.ndarray) -> DecodedMotion:
        z = np.ascontiguousarray(motion, dtype=np.float32)
        key = hashlib.sha1(z.tobytes() + str(z.shape).encode()).digest()
        if key not in self.cache:
            self.cache[key] = self.decode(z, self.fps)
        return self.cache[key]

    def smpl(self, motion: np.ndarray) -> np.ndarray:
        """``(F, 24, 3)`` SMPL joints of the decoded motion."""
        d = self.decoded(motion)
        return smpl24_joints(d.joints, d.skeleton)


def body_measures(joints: np.ndarray, fps: float, condition: AudioCondition) -> dict[str, float]:
    """The per-phrase body metrics of SMPL joints ``(F, 24, 3)`` against the phrase's music."""
    beats = body_beats(joints, fps, condition.beat_times)
    return {
        "bas_body_music_to_motion": beats.music_to_motion,
        "bas_body_motion_to_music": beats.motion_to_music,
        "bas_body_chance": beats.chance,
        "kinematic_beats_per_s": beats.beats_per_s,
        "pfc": physical_foot_contact(joints, fps, ROOT, ANKLES, TOES),
        "foot_skate_ratio": foot_skate(joints, fps, ANKLES, TOES).ratio,
    }


def body_row(
    decoder: BodyDecoder,
    motion: np.ndarray,
    condition: AudioCondition,
    mismatch: AudioCondition | None,
) -> dict[str, float]:
    """Every per-phrase body metric of one returned motion (``mismatch``: another phrase's
    music, for ``bas_body_mismatched``)."""
    joints = decoder.smpl(motion)
    row = body_measures(joints, decoder.fps, condition)
    if mismatch is not None:
        other = body_beats(joints, decoder.fps, mismatch.beat_times)
        row["bas_body_mismatched"] = other.music_to_motion
    return row


# ---------------------------------------------------------------- the set's distances


def windows(joints: np.ndarray, fps: float) -> list[np.ndarray]:
    """``WINDOW_S`` windows every ``HOP_S`` (the whole motion when it is shorter)."""
    size, hop = round(WINDOW_S * fps), max(1, round(HOP_S * fps))
    if joints.shape[0] <= size:
        return [joints]
    return [joints[s : s + size] for s in range(0, joints.shape[0] - size + 1, hop)]


def window_features(joints: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """``{"k": (W, 72), "g": (W, 32)}`` features of a motion's windows."""
    parts = windows(joints, fps)
    return {s: np.stack([f(w, fps) for w in parts]) for s, f in BODY_SPACES.items()}


@dataclass(frozen=True)
class BodyReference:
    """The reference's window features and the z-scoring they define."""

    rows: dict[str, np.ndarray]  # z-scored (n, d)
    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray]
    description: str

    def z(self, space: str, x: np.ndarray) -> np.ndarray:
        return (x - self.mean[space]) / self.std[space]


def body_reference(
    decoder: BodyDecoder, motions: Sequence[np.ndarray], description: str
) -> BodyReference:
    """The decoded reference motions' features and statistics."""
    feats = [window_features(decoder.smpl(m), decoder.fps) for m in motions]
    raw = {s: np.concatenate([f[s] for f in feats]) for s in BODY_SPACES}
    mean = {s: x.mean(axis=0) for s, x in raw.items()}
    std = {s: np.maximum(x.std(axis=0), STD_FLOORS[s]) for s, x in raw.items()}
    rows = {s: (x - mean[s]) / std[s] for s, x in raw.items()}
    return BodyReference(rows, mean, std, description)


def distance_estimates(
    members: Sequence[np.ndarray], target: np.ndarray, seed: int
) -> tuple[Estimate, Estimate]:
    """(FID, KID) of the z-scored rows of the phrases ``members`` against ``target``, phrases
    resampled; FID is NaN below ``FID_MIN_RATIO`` x d rows on either side."""
    n_rows = int(sum(x.shape[0] for x in members))

    rows = functools.partial(member_rows, members)

    kid = bootstrap_statistic(lambda idx: kernel_distance(rows(idx), target), len(members), seed)
    kid = Estimate(kid.value, kid.low, kid.high, n_rows)
    if min(n_rows, target.shape[0]) < FID_MIN_RATIO * target.shape[1]:
        return Estimate(float("nan"), float("nan"), float("nan"), n_rows), kid
    fid = bootstrap_statistic(
        lambda idx: frechet_distance(rows(idx), target), len(members), seed, interval="normal"
    )
    return Estimate(fid.value, max(fid.low, 0.0), fid.high, n_rows), kid


def body_set_estimates(
    decoder: BodyDecoder,
    returned: Sequence[Sequence[np.ndarray]],
    reference: BodyReference,
    seed: int,
) -> dict[str, Estimate]:
    """FID and KID of the returned motions' body features against the reference; the rows of
    a phrase (its windows, all seeds) are resampled together, ``n`` counts rows."""
    feats = [[window_features(decoder.smpl(m), decoder.fps) for m in g] for g in returned]
    out: dict[str, Estimate] = {}
    for space in BODY_SPACES:
        members = [reference.z(space, np.concatenate([f[space] for f in g])) for g in feats]
        fid, kid = distance_estimates(members, reference.rows[space], seed)
        out[f"fid_{space}_body"], out[f"kid_{space}_body"] = fid, kid
    return out


@dataclass(frozen=True)
class BodyContext:
    """What a set's body metrics need: the decoder (with its cache), the reference and the
    body verdict's bounds (both from the decoded capture takes)."""

    decoder: BodyDecoder
    reference: BodyReference
    bounds: dict[str, float]

    def row(
        self, motion: np.ndarray, condition: AudioCondition, mismatch: AudioCondition | None
    ) -> dict[str, float]:
        return body_row(self.decoder, motion, condition, mismatch)

    def set_estimates(
        self, returned: Sequence[Sequence[np.ndarray]], seed: int
    ) -> dict[str, Estimate]:
        return body_set_estimates(self.decoder, returned, self.reference, seed)


def head_angle_p95(decoded: DecodedMotion) -> float:
    """The 95th percentile over frames of the head (Head -> its end site) against the upper
    torso (Chest -> Neck), degrees."""
    names = decoded.skeleton.names
    torso = (names.index(TORSO[0]), names.index(TORSO[1]))
    head = (names.index(HEAD[0]), names.index(HEAD[1]))
    return float(np.percentile(segment_angles(decoded.joints, head, torso), HEAD_PERCENTILE))


def verdict_measures(decoded: DecodedMotion) -> dict[str, float]:
    """What the body verdict bounds: skating, head angle, floor penetration."""
    smpl = smpl24_joints(decoded.joints, decoded.skeleton)
    return {
        "foot_skate_ratio": foot_skate(smpl, decoded.fps, ANKLES, TOES).ratio,
        "head_angle_p95": head_angle_p95(decoded),
        "floor_penetration": floor_penetration(decoded.joints),
    }


def calibrate_bounds(decoder: BodyDecoder, capture: Sequence[np.ndarray]) -> dict[str, float]:
    """The body verdict's bounds: the largest value of each measure over the decoded capture
    phrases, plus its margin."""
    measured = [verdict_measures(decoder.decoded(m)) for m in capture]
    return {k: max(r[k] for r in measured) + margin for k, margin in BODY_MARGINS.items()}


def build_body_context(fps: float, capture: Sequence[np.ndarray]) -> BodyContext:
    """The body context of an evaluation: ``capture`` (the shipped CMU phrases) decoded as the
    reference of the body's distances and the calibration of the body verdict."""
    decoder = BodyDecoder(fps)
    frames = sum(m.shape[0] for m in capture)
    description = (
        f"{len(capture)} phrases of encoded CMU motion capture (subject 131, {frames} frames), "
        f"decoded by render.decode, in {WINDOW_S:g} s windows every {HOP_S:g} s"
    )
    reference = body_reference(decoder, capture, description)
    return BodyContext(decoder, reference, calibrate_bounds(decoder, capture))
