"""Motion matching against the latent: which capture frame plays at each output frame.

Every half beat (the latent's phase crossing 0 or 0.5; at a fixed ``STRIDE_S`` when it has no
tempo) the database is searched (brute force over the standardised features, ``(N, 32)``) for
the frame whose latent part best matches the latent's now and next second and whose pose part
best matches the pose playing now (the latent's features clipped to the range the capture
covers, 2nd-98th percentile: a tension no body in it reaches asks for the lowest it has, and
does not drown every other feature). Continuing the segment playing now costs nothing extra;
a switch must beat it by ``SWITCH_MARGIN`` and ``SWITCH_SHARE`` of it, and come at least
``BLEND_S`` after the last one, so the body does not blend all the time. Each segment is
time-warped, within ``WARP`` and never while both feet are off the floor, so that the
capture's beats (its unwrapped phase, from its kinematic beats) advance as the latent's do: the
capture's beats land on the latent's. A switch cross-fades from the old segment, which plays on,
to the new over ``BLEND_S``.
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


def _rate(db: MotionDatabase, start: float, frames: int, cycles: float, ratio: float) -> float:
    """The playback rate over the next ``frames`` output frames that makes the capture advance
    ``cycles`` beats, inside ``WARP``; 1 when airborne or out of beats."""
    i0 = int(start)
    span = max(1, round(frames * ratio))
    end = min(int(db.take_end[i0]), i0 + round(span * WARP[1]) + 1)
    if end <= i0 + 1 or cycles <= 0:
        return 1.0
    if not db.contact[i0 : i0 + span + 1].any(axis=1).all():
        return 1.0  # never warp a flight
    beats = db.beat_count[i0 : end + 1]
    goal = np.interp(start, np.arange(i0, end + 1), beats) + cycles
    if goal > beats[-1]:
        return 1.0
    target = i0 + float(np.interp(goal, beats, np.arange(beats.size)))
    return float(np.clip((target - start) / (frames * ratio), *WARP))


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
    pos = float(np.argmin(_costs(db, query[0], None, valid)))
    last_switch, switches, rate = -blend, 0, 1.0
    bounds = np.append(stops, frames)
    for k, (a, b) in enumerate(itertools.pairwise(bounds)):
        if k > 0:
            playing = round(pos)
            ends = db.take_end[playing] - playing < (b - a + blend) * ratio * WARP[1]
            cost = _costs(db, query[a], db.standard[1][playing], ~banned)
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
                n = min(blend, frames - a)
                steps = np.arange(n)
                previous[a : a + n] = np.minimum(
                    old + (steps + 1) * old_rate * ratio, db.take_end[int(old)]
                )
                t = (steps + 1) / (blend + 1)
                weight[a : a + n] = t * t * (3 - 2 * t)
        cycles = unwrapped[min(b, frames - 1)] - unwrapped[a] if tempo else 0.0
        rate = _rate(db, pos, b - a, cycles, ratio) if tempo else 1.0
        steps = np.arange(b - a)
        current[a:b] = np.minimum(pos + steps * rate * ratio, db.take_end[int(pos)])
        warp[a:b] = rate
        pos = min(pos + (b - a) * rate * ratio, float(db.take_end[int(pos)]))
    return Schedule(current, previous, weight, len(stops), switches, warp)


def _base(name: str) -> str:
    return name.removesuffix("_mirror")
