"""Is the decoded body on the beat? Decoded ground truth of the built-in corpus, per phrase.

    PYTHONPATH=src python benchmarks/bench_body_beats.py [--seeds 9001 0] [--tracks 3]

For each seed, ``synth-data``'s corpus of ``--tracks`` tracks is written to a temporary folder
and every phrase of at least ``MIN_S`` is decoded (``render/decode.py``). Each row: the body
BAS music-to-motion of the decoded body (SMPL's 24 joints, sigma 0.05 s,
``validation/body_beats.py``) beside its chance level (random circular shifts), and the
median signed lag (s) from the body's kinematic beats to the nearest beat (positive: the
body's speed dips come after the beats); the same for the decoder's schedule, the lag of the
capture's counted beats as played (``matching.py``) to the latent's. Rows are JSON, then the
mean of each seed and of all.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from cc_motiongen.config.settings import load_settings
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.render.database import load_database
from cc_motiongen.render.decode import decode_motion
from cc_motiongen.render.matching import match
from cc_motiongen.render.smpl import smpl24_joints
from cc_motiongen.validation.body_beats import body_beats, body_kinematic_beats

MIN_S = 6.0
FPS = 30.0


def signed_lag(events: np.ndarray, beats: np.ndarray) -> float:
    """Median over ``events`` of the signed distance (s) to the nearest of ``beats``."""
    if events.size == 0 or beats.size == 0:
        return float("nan")
    d = events[:, None] - beats[None, :]
    return float(np.median(d[np.arange(events.size), np.argmin(np.abs(d), axis=1)]))


def schedule_lag(z: np.ndarray, period: float) -> float:
    """Median (s) of the capture's beat count as played minus the latent's, wrapped."""
    db = load_database()
    schedule = match(db, z, FPS)
    played = np.interp(schedule.current, np.arange(db.frames), db.beat_count)
    latent = np.unwrap(2 * np.pi * z[:, 22].astype(np.float64)) / (2 * np.pi)
    wrapped = np.mod(played - latent + 0.5, 1.0) - 0.5  # capture ahead: > 0
    return float(-np.median(wrapped) * period)


def phrase_rows(seed: int, tracks: int) -> list[dict[str, object]]:
    settings = load_settings()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        synth_corpus(
            Path(tmp), settings.audio, settings.motion, tracks=tracks, seed=seed, progress=False
        )
        loader = PhraseLoader(tmp, settings.audio, settings.data, settings.motion)
        for i in range(len(loader)):
            phrase = loader.load(i)
            if phrase.motion is None or phrase.duration < MIN_S:
                continue
            decoded = decode_motion(phrase.motion, FPS)
            joints = smpl24_joints(decoded.joints, decoded.skeleton)
            body = body_beats(joints, FPS, phrase.beat_times)
            beats = phrase.beat_times
            period = float(np.median(np.diff(beats)))
            rows.append(
                {
                    "seed": seed,
                    "track": phrase.track_id,
                    "phrase": i,
                    "bas": round(body.music_to_motion, 3),
                    "chance": round(body.chance, 3),
                    "dip_lag_s": round(signed_lag(body_kinematic_beats(joints, FPS), beats), 3),
                    "schedule_lag_s": round(schedule_lag(phrase.motion, period), 3),
                    "mean_warp": round(decoded.stats.mean_warp, 3) if decoded.stats else None,
                }
            )
    return rows


def summary(rows: list[dict[str, object]]) -> dict[str, float]:
    def mean(key: str) -> float:
        return round(float(np.mean([float(r[key]) for r in rows])), 3)

    return {
        "phrases": len(rows),
        "bas": mean("bas"),
        "chance": mean("chance"),
        "bas_minus_chance": round(mean("bas") - mean("chance"), 3),
        "dip_lag_s": mean("dip_lag_s"),
        "schedule_lag_s": mean("schedule_lag_s"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[9001, 0])
    parser.add_argument("--tracks", type=int, default=3)
    args = parser.parse_args()
    every = []
    for seed in args.seeds:
        rows = phrase_rows(seed, args.tracks)
        for row in rows:
            print(json.dumps(row))
        print(json.dumps({"seed": seed, **summary(rows)}))
        every += rows
    print(json.dumps({"seed": "all", **summary(every)}))


if __name__ == "__main__":
    main()
