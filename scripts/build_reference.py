"""Encode the CMU takes of ../shared/data/mocap into the reference motion set shipped with the
package (``src/cc_motiongen/assets/reference/cmu-131.npz``), which ``cc-motiongen evaluate``
compares generated motion with where the music has no ground truth (docs/evaluation.md).

Usage: ``python scripts/build_reference.py [--mocap DIR] [--out FILE]``. Deterministic: the same
takes and settings give the same arrays.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from cc_motiongen.atomic import write_atomic
from cc_motiongen.config import load_settings
from cc_motiongen.data.bvh import parse_bvh
from cc_motiongen.data.mocap import encode_take

REPO = Path(__file__).resolve().parents[1]
MOCAP = REPO / ".." / "shared" / "data" / "mocap"
OUT = REPO / "src" / "cc_motiongen" / "assets" / "reference" / "cmu-131.npz"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mocap", type=Path, default=MOCAP)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    settings = load_settings()
    arrays: dict[str, np.ndarray] = {}
    for path in sorted(args.mocap.glob("*.bvh")):
        phrases = encode_take(parse_bvh(path), fps=settings.motion.fps, audio=settings.audio)
        for k, phrase in enumerate(phrases):
            arrays[f"{path.stem}_p{k:03d}"] = phrase.motion.astype(np.float32)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, fps=np.float32(settings.motion.fps), **arrays)
    write_atomic(args.out, buffer.getvalue())
    frames = sum(a.shape[0] for a in arrays.values())
    print(f"wrote {args.out}: {len(arrays)} phrases, {frames} frames")


if __name__ == "__main__":
    main()
