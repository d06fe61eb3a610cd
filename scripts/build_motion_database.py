"""Build the decoder's motion database from the dance capture, reproducibly.

    PYTHONPATH=src python scripts/build_motion_database.py [DATA]   # DATA: ../shared/data

Reads ``DATA/mocap-dance/*.bvh`` (CMU subject 05, modern dance and ballet, on the CC_Base
skeleton) and ``DATA/mocap/*.bvh`` (CMU subject 131), retargets each onto the CMU skeleton
(``data/retarget.py``), adds its left-right mirror, and writes
``src/cc_motiongen/assets/motion_database.npz`` with its sha256 (``motion_database.sha256``) and
credit (``motion_database.CREDIT.txt``). The same inputs give the same bytes.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

from cc_motiongen.atomic import write_atomic
from cc_motiongen.data.mocap import read_take
from cc_motiongen.data.retarget import mirror_cmu
from cc_motiongen.render.database import (
    CHECKSUM_NAME,
    DATABASE_NAME,
    build_database,
    save_database,
    take_frames,
)

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "src" / "cc_motiongen" / "assets"
CREDIT = (
    "motion_database.npz: motion capture from the CMU Graphics Lab Motion Capture Database,\n"
    "subject 05 (modern dance / ballet, takes 05_02-05_20, via the CC_Base conversion of\n"
    "github.com/DragonForgedTheArtist/IClone-CMU-Mocap) and subject 131 (takes 131_01-03),\n"
    "retargeted onto the CMU 31-joint skeleton, resampled to 30 fps and mirrored;\n"
    "built by scripts/build_motion_database.py.\n"
    "The data used in this project was obtained from mocap.cs.cmu.edu.\n"
    "The database was created with funding from NSF EIA-0196217.\n"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("data", nargs="?", type=Path, default=ROOT.parent / "shared" / "data")
    args = parser.parse_args()
    files = sorted((args.data / "mocap-dance").glob("*.bvh")) + sorted(
        (args.data / "mocap").glob("*.bvh")
    )
    if not files:
        raise SystemExit(f"no .bvh files in {args.data}/mocap-dance or {args.data}/mocap")
    takes = []
    for path in files:
        take, scale = read_take(path, 30.0)
        takes.append(take_frames(path.stem, take, scale))
        takes.append(take_frames(f"{path.stem}_mirror", mirror_cmu(take), scale))
        print(f"{path.name}: {takes[-1].local.shape[0]} frames at 30 fps (and its mirror)")
    data = save_database(build_database(takes))
    write_atomic(ASSETS / DATABASE_NAME, data)
    sha = hashlib.sha256(data).hexdigest()
    write_atomic(ASSETS / CHECKSUM_NAME, f"{sha}  {DATABASE_NAME}\n".encode("ascii"))
    write_atomic(ASSETS / "motion_database.CREDIT.txt", CREDIT.encode("utf-8"))
    print(f"wrote {ASSETS / DATABASE_NAME} ({len(data) / 2**20:.2f} MiB, sha256 {sha[:12]}...)")


if __name__ == "__main__":
    main()
