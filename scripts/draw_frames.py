"""Draw strips of skeleton frames (PNG) for looking at decoded dances beside capture.

    PYTHONPATH=src python scripts/draw_frames.py OUT.png --row "label=GEN_FOLDER" \
        --row "label=bvh:PATH.bvh" [--seconds 0.5] [--count 8] [--start 2]

A row is a generation folder (its ``best.npy`` decoded) or ``bvh:`` a BVH file on any skeleton
(retargeted). Each frame is drawn from the same oblique camera, centred on the hips, floor line
at y = 0, so poses compare at a glance.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cc_motiongen.render import quat
from cc_motiongen.render.skeleton import cmu, fk_matrices


def joints_of(spec: str) -> tuple[np.ndarray, float]:
    if spec.startswith("bvh:"):
        from cc_motiongen.data.mocap import read_take
        from cc_motiongen.render.database import take_frames

        take, scale = read_take(spec[4:], 30.0)
        tf = take_frames(Path(spec[4:]).stem, take, scale)
        pos, _ = fk_matrices(cmu(), tf.root, quat.to_matrix(tf.root_q), quat.to_matrix(tf.local))
        return pos, 30.0
    from cc_motiongen.render.decode import decode_generation

    motion, _ = decode_generation(spec)
    return motion.joints, motion.fps


def draw(ax: plt.Axes, pos: np.ndarray) -> None:
    sk = cmu()
    centre = pos[0].copy()
    p = pos - centre * np.array([1.0, 0.0, 1.0])
    sx, sy = p[:, 0] + 0.35 * p[:, 2], p[:, 1] + 0.12 * p[:, 2]
    ax.plot([-0.8, 0.8], [0, 0], color="0.7", lw=1)
    for j in range(1, len(sk.names)):
        q = sk.parents[j]
        left = "Left" in sk.names[j] or sk.names[j].startswith(("L", "l"))
        ax.plot([sx[q], sx[j]], [sy[q], sy[j]], color="tab:blue" if left else "tab:red", lw=2)
    head = sk.index("Head")
    ax.plot(sx[head], sy[head], "o", color="k", ms=5)
    ax.set_xlim(-0.8, 0.8)
    ax.set_ylim(-0.05, 1.75)
    ax.set_aspect("equal")
    ax.axis("off")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out", type=Path)
    parser.add_argument("--row", action="append", required=True)
    parser.add_argument("--seconds", type=float, default=0.5)
    parser.add_argument("--count", type=int, default=8)
    parser.add_argument("--start", type=float, default=1.0)
    parser.add_argument("--dpi", type=int, default=80)
    args = parser.parse_args()
    rows = [r.split("=", 1) for r in args.row]
    fig, axes = plt.subplots(len(rows), args.count, figsize=(1.3 * args.count, 2.0 * len(rows)))
    axes = np.atleast_2d(axes)
    for r, (label, spec) in enumerate(rows):
        pos, fps = joints_of(spec)
        for c in range(args.count):
            f = min(round((args.start + c * args.seconds) * fps), pos.shape[0] - 1)
            draw(axes[r, c], pos[f])
            axes[r, c].set_title(f"{f / fps:.1f} s", fontsize=7)
        axes[r, 0].text(-0.8, 1.7, label, fontsize=8, va="top")
    fig.tight_layout()
    fig.savefig(args.out, dpi=args.dpi)


if __name__ == "__main__":
    main()
