"""Motion matching against the latent: which capture frame plays at each output frame.

Every half beat (the latent's phase crossing 0 or 0.5; at a fixed ``STRIDE_S`` when it has no
tempo) the database is searched (brute force over the standardised features, ``(N, 32)``) for
the frame whose latent part best matches the latent's now and next second and whose pose part
best matches the pose playing now (the latent's features clipped to the range the capture
covers, 2nd-98th percentile: a tension no body in it reaches asks for the lowest it has, and
does not drown every other feature). Continuing the segment playing now costs nothing extra;
a switch must beat it by ``SWITCH_MARGIN`` and ``SWITCH_SHARE`` of it, and come at least
``BLEND_S`` after the last one, so the body does not blend all the time; a candidate whose
beat pace could not be warped to the latent's tempo within ``WARP`` pays for the shortfall
(``pace_cost``). Each segment is time-warped, within ``WARP`` and never while both feet are
off the floor, so that the capture's kinematic beats (``db.beat_count``, counted by the rule
the body is scored by: minima of the mean joint speed) land on the latent's beats: every half
beat the rate brings the capture's count to the latent's unwrapped phase modulo one beat, and
a new segment starts on the latent's position in the beat (``on_phase``). A switch
cross-fades from the old segment, which plays on, to the new over ``BLEND_S``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from cc_motiongen.render.database import MotionDatabase
from cc_motiongen.render.match_features import POSE_WEIGHT, latent_features, latent_weights
from cc_motiongen.types import MotionDim

SWITCH_MARGIN = 2.0  # in squared standardised units, and
SWITCH_SHARE = 0.2  # of the continuing cost
STRIDE_S = 1.0 / 3.0
BLEND_S = 0.25
WARP = (0.8, 1.25)
MIN_AHEAD_S = 1.2  # a candidate must have this much of its take left
NEAR_S = 0.5  # frames this close to the playing one count as continuing
PACE_WEIGHT = 20.0  # cost per squared warp factor (in log, over log WARP) beyond WARP


@dataclass(frozen=True)
class Schedule:
    """Per output frame: the database frame (fractional) of the segment playing, the previous
    segment's (during a cross-fade) and the weight of the current one (1: no blend)."""

    current: np.ndarray  # (F,) float, global database index
    previous: np.ndarray  # (F,)
    weight: np.ndarray  # (F,) in [0, 1]
    searches: int
    switches: int
    warp: np.ndarray  # (F,) the playback rate


def search_frames(z: np.ndarray, fps: float) -> np.ndarray:
    """Output frames where a search happens: half beats, or every ``STRIDE_S`` without tempo."""
    phase = z[:, MotionDim.PHASE].astype(np.float64)
    half = np.floor(2 * np.unwrap(2 * np.pi * phase) / (2 * np.pi))
    cross = np.flatnonzero(np.diff(half) != 0) + 1
    if np.count_nonzero(np.diff(phase) < -0.5) < 2:
        cross = np.arange(0, z.shape[0], max(1, round(STRIDE_S * fps)))
    return np.unique(np.concatenate([[0], cross]))


def _costs(
    db: MotionDatabase, query: np.ndarray, pose: np.ndarray | None, valid: np.ndarray
) -> np.ndarray:
    lat, pos = db.standard
    w = latent_weights()
    cost = np.sum((w * (lat - query)) ** 2, axis=1)
    if pose is not None:
        cost += POSE_WEIGHT**2 * np.sum((pos - pose) ** 2, axis=1) / pos.shape[1]
    return np.where(valid, cost, np.inf)


def phase_gap(x: np.ndarray | float) -> np.ndarray | float:
    """A difference of beat counts wrapped into ``[-0.5, 0.5)`` beats."""
    return np.mod(np.asarray(x) + 0.5, 1.0) - 0.5


def _aligned(count: float, phase: float) -> float:
    """The capture beat count nearest ``count`` equal to the latent's unwrapped ``phase``
    modulo one beat: the capture's beats on the latent's."""
    return count + float(phase_gap(phase - count))


def pace_cost(db: MotionDatabase, latent_pace: float) -> np.ndarray:
    """``(N,)`` what a candidate costs for the warp its pace would need beyond ``WARP`` to
    follow ``latent_pace`` (the latent's beats per second): 0 for a capture that can be brought
    to the latent's beats, growing with the squared shortfall (in log, over log ``WARP``)."""
    ask = np.abs(np.log(np.maximum(db.beat_pace, 1e-6) / max(latent_pace, 1e-6)))
    excess = np.maximum(ask - np.log(WARP[1]), 0.0) / np.log(WARP[1])
    return PACE_WEIGHT * excess**2


def _rate(db: MotionDatabase, start: float, frames: int, goal_phase: float, ratio: float) -> float:
    """The playback rate over the next ``frames`` output frames that brings the capture's beat
    count to the latent's beat position ``goal_phase`` (its unwrapped phase ``frames`` ahead)
    at their end (``_aligned``, nearest the count the capture's own pace would reach), so the
    capture's kinematic beats land on the latent's beats and an offset left by a switch is
    caught up, not kept. Inside ``WARP``; 1 when airborne or out of beats."""
    i0 = int(start)
    span = max(1, round(frames * ratio))
    end = min(int(db.take_end[i0]), i0 + round(span * WARP[1]) + 1)
    if end <= i0 + 1:
        return 1.0
    if not db.contact[i0 : i0 + span + 1].any(axis=1).all():
        return 1.0  # never warp a flight
    beats = db.beat_count[i0 : end + 1]
    now = float(np.interp(start, np.arange(i0, end + 1), beats))
    ahead = now + frames * ratio * float(np.median(np.diff(beats)))  # the capture's own pace
    goal = _aligned(ahead, goal_phase)
    if goal > beats[-1]:
        return 1.0
    if goal <= now:
        return WARP[0]
    target = i0 + float(np.interp(goal, beats, np.arange(beats.size)))
    return float(np.clip((target - start) / (frames * ratio), *WARP))


def on_phase(db: MotionDatabase, frame: int, phase: float) -> float:
    """The fractional database frame nearest ``frame``, in its take, whose beat count is aligned
    with the latent's unwrapped ``phase`` (``_aligned``): a new segment starts at the latent's
    position in the beat (at most half a capture beat from the frame the search found)."""
    lo, hi = int(db.take_start[db.take_of[frame]]), int(db.take_end[frame])
    beats = db.beat_count[lo : hi + 1]
    goal = float(np.clip(_aligned(beats[frame - lo], phase), beats[0], beats[-1]))
    return min(lo + float(np.interp(goal, beats, np.arange(beats.size))), float(hi))


def match(db: MotionDatabase, z: np.ndarray, fps: float, exclude: tuple[str, ...] = ()) -> Schedule:
    """The playback schedule of latent ``z`` (see the module)."""
    frames = z.shape[0]
    ratio = db.fps / fps  # database frames per output frame at rate 1
    query = np.clip((latent_features(z, fps) - db.mean[:19]) / db.std[:19], *db.reach)
    ahead = db.take_end - np.arange(db.frames) >= MIN_AHEAD_S * db.fps
    banned = np.isin(db.take_of, [i for i, n in enumerate(db.take_names) if _base(n) in exclude])
    valid = ahead & ~banned
    if not valid.any():
        raise ValueError("every take of the motion database is excluded")
    stops = search_frames(z, fps)
    unwrapped = np.unwrap(2 * np.pi * z[:, MotionDim.PHASE].astype(np.float64)) / (2 * np.pi)
    tempo = len(stops) > 1 and np.count_nonzero(np.diff(z[:, MotionDim.PHASE]) < -0.5) >= 2
    current = np.zeros(frames)
    previous = np.zeros(frames)
    weight = np.ones(frames)
    warp = np.ones(frames)
    blend = max(2, round(BLEND_S * fps))
    pace = np.gradient(unwrapped) * fps  # the latent's beats per second

    def fit(k: int) -> np.ndarray | float:  # the pace a candidate at output frame k must keep
        return pace_cost(db, float(pace[k])) if tempo else 0.0

    pos = float(np.argmin(_costs(db, query[0], None, valid) + fit(0)))
    if tempo:
        pos = on_phase(db, int(pos), unwrapped[0])
    last_switch, switches, rate = -blend, 0, 1.0
    bounds = np.append(stops, frames)
    for k, (a, b) in enumerate(itertools.pairwise(bounds)):
        if k > 0:
            playing = round(pos)
            ends = db.take_end[playing] - playing < (b - a + blend) * ratio * WARP[1]
            cost = _costs(db, query[a], db.standard[1][playing], ~banned) + fit(a)
            stay = np.inf if ends else cost[playing]
            near = (db.take_of == db.take_of[playing]) & (
                np.abs(np.arange(db.frames) - playing) < NEAR_S * db.fps
            )
            cost[near | ~valid] = np.inf
            best = int(np.argmin(cost))
            better = cost[best] + SWITCH_MARGIN < (1 - SWITCH_SHARE) * stay
            if ends or (better and a - last_switch >= blend):
                old, old_rate = pos, rate
                pos, last_switch, switches = float(best), a, switches + 1
                if tempo:
                    pos = on_phase(db, best, unwrapped[a])
                n = min(blend, frames - a)
                steps = np.arange(n)
                previous[a : a + n] = np.minimum(
                    old + (steps + 1) * old_rate * ratio, db.take_end[int(old)]
                )
                t = (steps + 1) / (blend + 1)
                weight[a : a + n] = t * t * (3 - 2 * t)
        goal = unwrapped[min(b, frames - 1)]
        rate = _rate(db, pos, b - a, goal, ratio) if tempo else 1.0
        steps = np.arange(b - a)
        current[a:b] = np.minimum(pos + steps * rate * ratio, db.take_end[int(pos)])
        warp[a:b] = rate
        pos = min(pos + (b - a) * rate * ratio, float(db.take_end[int(pos)]))
    return Schedule(current, previous, weight, len(stops), switches, warp)


def _base(name: str) -> str:
    return name.removesuffix("_mirror")
