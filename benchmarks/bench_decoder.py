"""The decoder's inverse figures and the render speed (docs/render.md), device line first.

    PYTHONPATH=src python benchmarks/bench_decoder.py [--synth-seconds 30]

For every encoded CMU phrase (ground truth of a body) and one built-in-corpus track (the latent
the bundled model learnt from): decode, write BVH, re-encode, and print the inverse figures
(render/inverse.py); then the time of decoding and of rendering a ``--synth-seconds`` clip as a
ratio to the clip's length (< 1: faster than real time).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from cc_motiongen.config import Settings
from cc_motiongen.data.bvh import parse_bvh
from cc_motiongen.data.mocap import encode_take
from cc_motiongen.device import capabilities
from cc_motiongen.render.decode import decode_motion
from cc_motiongen.render.inverse import inverse_report
from cc_motiongen.render.video import write_mp4

MOCAP = Path(__file__).resolve().parents[1].parent.parent / "shared" / "data" / "mocap"


def corpus_latent(seconds: float) -> np.ndarray:
    from cc_motiongen.data.synthetic import synth_track

    settings = Settings()
    with tempfile.TemporaryDirectory() as tmp:
        folder = synth_track(tmp, "t0", 3, settings.audio, settings.motion, duration=seconds + 4)
        return np.concatenate([np.load(p) for p in sorted(folder.glob("*.motion.npy"))])


def figures(name: str, z: np.ndarray) -> dict[str, object]:
    start = time.perf_counter()
    motion = decode_motion(z, 30.0)
    seconds = time.perf_counter() - start
    report = inverse_report(z, motion)
    return {
        "kind": "inverse",
        "latent": name,
        "frames": int(z.shape[0]),
        "decode_s": round(seconds, 2),
        **report.__dict__,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--synth-seconds", type=float, default=30.0)
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    settings = Settings()
    for path in sorted(MOCAP.glob("*.bvh")):
        for i, phrase in enumerate(encode_take(parse_bvh(path), fps=30.0, audio=settings.audio)):
            print(json.dumps(figures(f"{path.stem}/{i}", phrase.motion), default=str))
    z = corpus_latent(args.synth_seconds)[: round(args.synth_seconds * 30)]
    print(json.dumps(figures("corpus seed 3", z), default=str))
    motion = decode_motion(z, 30.0)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        write_mp4(Path(tmp) / "d.mp4", motion, None)
        render = time.perf_counter() - start
    print(
        json.dumps(
            {
                "kind": "render",
                "clip_s": motion.duration,
                "render_s": round(render, 2),
                "ratio": round(render / motion.duration, 3),
            }
        )
    )


if __name__ == "__main__":
    main()
