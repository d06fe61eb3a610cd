"""Write ``src/cc_motiongen/assets/cmu_skeleton.bvh``: the package's CMU 31-joint hierarchy.

    PYTHONPATH=src python scripts/build_cmu_skeleton.py [--data ../shared/data]

Subject 131's hierarchy (``mocap/131_01.bvh``) in metres with two frames of zero rotation: the
skeleton every take is retargeted onto (``data/retarget.py``) and the decoder animates.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cc_motiongen.atomic import write_atomic
from cc_motiongen.data.bvh import BvhJoint, detect_unit_scale, parse_bvh

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "src" / "cc_motiongen" / "assets" / "cmu_skeleton.bvh"


def hierarchy_text(joints: tuple[BvhJoint, ...], scale: float) -> str:
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad, joint = "\t" * depth, joints[j]
        off = " ".join(f"{v * scale:.6f}" for v in joint.offset)
        if joint.end_site:
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {off}", f"{pad}}}"])
            return
        head = "ROOT" if joint.parent < 0 else "JOINT"
        lines.extend([f"{pad}{head} {joint.name}", f"{pad}{{", f"{pad}\tOFFSET {off}"])
        lines.append(f"{pad}\tCHANNELS {len(joint.channels)} {' '.join(joint.channels)}")
        for c, child in enumerate(joints):
            if child.parent == j:
                emit(c, depth + 1)
        lines.append(f"{pad}}}")

    emit(0, 0)
    width = sum(len(j.channels) for j in joints)
    zeros = " ".join(["0"] * width)
    lines += ["MOTION", "Frames: 2", "Frame Time: 0.0333333", zeros, zeros]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    args = parser.parse_args()
    take = parse_bvh(args.data / "mocap" / "131_01.bvh")
    write_atomic(OUT, hierarchy_text(take.joints, detect_unit_scale(take)).encode("ascii"))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
