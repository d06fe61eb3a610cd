"""What the report's dance player costs, device line first.

    PYTHONPATH=src python benchmarks/bench_player.py OUT/ [--repeat 2]

On a generation folder (``make demo`` writes ``demo-out/``): the report without the player (PNG
and page), the player given the decoding (the demo's way: Ogg encoding and payload only), the
player decoding itself (``generate``'s and ``report``'s way) next to the decoding alone, and the
page's size with and without the player. Times are the best of
``--repeat`` runs, as ratios to the report without the player.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

from cc_motiongen.device import capabilities
from cc_motiongen.output.folder import load_generation
from cc_motiongen.render.decode import decode_motion
from cc_motiongen.report.figure import render_png
from cc_motiongen.report.page import render_html
from cc_motiongen.report.player import player_html, player_parts


def best_of(repeat: int, work: Callable[[], object]) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    print(json.dumps({"kind": "device", "device": capabilities("cpu").describe()}))
    data = load_generation(args.out)
    png = render_png(data)
    decoded = decode_motion(data.best, data.fps)  # warm: imports, database
    plain = best_of(args.repeat, lambda: render_html(data, render_png(data)))
    given = best_of(args.repeat, lambda: player_html(player_parts(args.out, data, decoded), data))
    preview = best_of(args.repeat, lambda: player_parts(args.out, data))
    full = best_of(args.repeat, lambda: decode_motion(data.best, data.fps))
    parts = player_parts(args.out, data, decoded)
    sizes = {
        "page_without_player_kB": len(render_html(data, png).encode()) / 1e3,
        "page_with_player_kB": len(render_html(data, png, player_html(parts, data)).encode()) / 1e3,
        "ogg_kB": len(parts.audio or b"") / 1e3,
    }
    row = {
        "frames": int(data.best.shape[0]),
        "report_without_player_s": round(plain, 3),
        "player_given_decoding_s": round(given, 3),
        "player_decoding_s": round(preview, 3),
        "decode_s": round(full, 3),
        "ratio_given": round(given / plain, 3),
        "ratio_preview": round(preview / plain, 3),
        **{k: round(v, 1) for k, v in sizes.items()},
    }
    print(json.dumps(row))


if __name__ == "__main__":
    main()
