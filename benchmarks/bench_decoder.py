"""The decoder in body space and its inverse figures, device line first.

    PYTHONPATH=src python benchmarks/bench_decoder.py [GEN_FOLDER ...] [--data ../shared/data]

For every capture take (the dance takes and the subject-131 takes): its own latent (the
encoder's) decoded with that take and its mirror left out of the database, beside the capture
itself; and for each generation folder given (``cc-motiongen generate --audio SONG``), its
``best.npy`` decoded. Each row: the body measures (``validation/body_beats.py``: sliding share
of contact frames and toe speed in contact, head angle p95/max, median wrist distance, hands
above shoulders, jitter, hip speed, turn rate), for the takes the mean joint position error
against the capture, and the inverse figures (``render/inverse.py``: horizontal root path and
heading after the encoder's filter, relative errors of tension/momentum/stability). Last, the
time of decoding 30 s at 30 fps (best of 3). Rows are JSON, then a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cc_motiongen.data.mocap import read_take
from cc_motiongen.device import capabilities
from cc_motiongen.render import quat
from cc_motiongen.render.database import take_frames
from cc_motiongen.render.decode import DecodedMotion, decode_motion
from cc_motiongen.render.inverse import inverse_report
from cc_motiongen.render.skeleton import cmu, fk_matrices
from cc_motiongen.validation.body_beats import BodyMeasures, measure_body

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
COLUMNS = (
    "sliding",
    "contact_speed",
    "head_p95",
    "head_max",
    "wrist_distance",
    "hands_up",
    "jitter",
    "hip_speed",
    "turn_rate",
)


def body_row(kind: str, name: str, body: BodyMeasures, **extra: object) -> dict[str, object]:
    return {"kind": kind, "name": name, **{k: round(getattr(body, k), 3) for k in COLUMNS}, **extra}


def inverse_row(z: np.ndarray, motion: DecodedMotion) -> dict[str, object]:
    report = inverse_report(z, motion)
    rel = {k: [round(v, 3) for v in pair] for k, pair in report.relative.items()}
    return {
        "root_mm": round(report.position_mm, 4),
        "yaw_deg": round(report.yaw_deg, 4),
        "relative_med_p95": rel,
        "lowest_m": round(report.lowest_foot_m, 4),
    }


def takes(data: Path) -> list[Path]:
    return sorted((data / "mocap-dance").glob("*.bvh")) + sorted((data / "mocap").glob("*.bvh"))


def capture_rows(path: Path) -> list[dict[str, object]]:
    sk = cmu()
    take, scale = read_take(path, 30.0)
    frames = take_frames(path.stem, take, scale)
    capture, _ = fk_matrices(
        sk, frames.root, quat.to_matrix(frames.root_q), quat.to_matrix(frames.local)
    )
    motion = decode_motion(frames.z, 30.0, exclude=(path.stem,))
    start = (capture[0, 0] - motion.joints[0, 0]) * np.array([1.0, 0.0, 1.0])  # the latent's
    error = np.linalg.norm(motion.joints + start - capture, axis=2).mean()  # path starts at 0
    stats = motion.stats.__dict__ if motion.stats else {}
    return [
        body_row("capture", path.stem, measure_body(capture, sk.names, 30.0)),
        body_row(
            "decoded take",
            path.stem,
            measure_body(motion.joints, sk.names, 30.0),
            joint_error_m=round(float(error), 3),
            **inverse_row(frames.z, motion),
            **{k: round(v, 3) for k, v in stats.items()},
        ),
    ]


def generated_row(folder: Path) -> dict[str, object]:
    z = np.load(folder / "best.npy").astype(np.float64)
    fps = float(json.loads((folder / "result.json").read_text())["fps"])
    motion = decode_motion(z, fps)
    stats = motion.stats.__dict__ if motion.stats else {}
    return body_row(
        "generated",
        folder.name,
        measure_body(motion.joints, motion.skeleton.names, fps),
        **inverse_row(z, motion),
        **{k: round(v, 3) for k, v in stats.items()},
    )


def decode_time(z: np.ndarray, repeat: int = 3) -> float:
    decode_motion(z, 30.0)  # warm: the database
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        decode_motion(z, 30.0)
        times.append(time.perf_counter() - start)
    return min(times)


def markdown(rows: list[dict[str, object]]) -> str:
    head = "| kind | name | " + " | ".join(COLUMNS) + " | joint error m |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 3)]
    for r in rows:
        cells = [str(r[c]) for c in COLUMNS]
        lines.append(
            f"| {r['kind']} | {r['name']} | "
            + " | ".join(cells)
            + f" | {r.get('joint_error_m', '')} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("generated", nargs="*", type=Path)
    parser.add_argument("--data", type=Path, default=DATA)
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    rows: list[dict[str, object]] = []
    for path in takes(args.data):
        rows += capture_rows(path)
    for folder in args.generated:
        rows.append(generated_row(folder))
    for row in rows:
        print(json.dumps(row))
    latents = [np.load(f / "best.npy") for f in args.generated] or [
        take_frames(p.stem, *read_take(p, 30.0)).z for p in takes(args.data)[:4]
    ]
    z = np.concatenate(latents)[:900].astype(np.float64)
    seconds = decode_time(z)
    print(json.dumps({"kind": "speed", "frames": z.shape[0], "decode_s": round(seconds, 3)}))
    print(markdown(rows))


if __name__ == "__main__":
    main()
