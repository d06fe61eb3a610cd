"""Markdown tables of an ``evaluation.json`` (``cc-motiongen evaluate``) for the README.

Usage: ``python scripts/results_table.py EVAL/evaluation.json [--grid] [--checks]
[--before OLD/evaluation.json]``. Prints, per set, the base cell, its ablations and ``--compare``
models and the set's ground truth as columns and the headline metrics as rows, each
``value [low, high]``; ``--cell CxSxG`` shows that grid cell instead of the base cell;
``--before`` puts another evaluation's same cell (else its base cell) of the same set first
(e.g. the previously shipped model on the same sets); ``--checks`` adds every check's raw pass
rate; ``--grid`` adds the grid cells (pass rate, musicality, BAS, FID_k and seconds per minute
of music).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from cc_motiongen.evaluation.page import MAIN_METRICS

CHANNEL_RATIOS = tuple(f"channel_median_ratio.{c}" for c in ("tension", "momentum", "stability"))
ROWS = (*MAIN_METRICS, *CHANNEL_RATIOS)  # the page's headline metrics, the channel ratios
GRID_ROWS = ("raw_pass_rate", "musicality", "bas_music_to_motion", "fid_k")


def fmt(metric: dict[str, Any] | None, digits: int = 3) -> str:
    if not metric or metric.get("value") is None:
        return "–"
    value, low, high = metric["value"], metric.get("low"), metric.get("high")
    text = f"{value:.{digits}g}" if abs(value) >= 100 else f"{value:.{digits}f}"
    if low is None or high is None or low == high:
        return text
    return f"{text} [{low:.{digits}g}, {high:.{digits}g}]"


def base_columns(
    doc: dict[str, Any], record: dict[str, Any], cell: dict[str, Any] | None = None
) -> list[tuple[str, dict]]:
    """The columns of ``cell`` (default: the base cell) and of the ablations and models there."""
    base = cell or doc["base_cell"]
    same = [
        c
        for c in record["cells"]
        if all(c[k] == v for k, v in base.items()) or str(c["ablation"]).startswith("model:")
    ]
    label = "shipped" if base == doc["base_cell"] else "{candidates}x{steps}x{guidance:g}"
    return [(c["ablation"] or label.format(**base), c["metrics"]) for c in same]


def set_table(
    doc: dict[str, Any],
    name: str,
    record: dict[str, Any],
    before: dict[str, Any] | None = None,
    checks: bool = False,
    cell: dict[str, Any] | None = None,
) -> list[str]:
    columns = base_columns(doc, record, cell)
    if before is not None and name in before["sets"]:
        old = base_columns(before, before["sets"][name], cell) or base_columns(
            before, before["sets"][name]
        )
        columns.insert(0, ("before", old[0][1]))
    if record.get("ground_truth"):
        columns.append(("ground truth", record["ground_truth"]))
    lines = [
        f"**{name}** ({record['n_phrases']} phrases, {record['music_s']:.0f} s of music; "
        f"FID against {record['fid_against']})",
        "",
        "| metric | " + " | ".join(c for c, _ in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    rows = list(ROWS)
    if checks:
        rows += sorted(k for k in columns[-1][1] if k.startswith("raw_pass_rate."))
        rows = sorted(set(rows), key=rows.index)
    for row in rows:
        lines.append(f"| `{row}` | " + " | ".join(fmt(m.get(row)) for _, m in columns) + " |")
    return lines


def grid_table(record: dict[str, Any]) -> list[str]:
    lines = [
        "| candidates | steps | guidance | " + " | ".join(GRID_ROWS) + " | s per min of music |",
        "|---|---|---|" + "---|" * (len(GRID_ROWS) + 1),
    ]
    for c in record["cells"]:
        if c["ablation"] is None:
            values = " | ".join(fmt(c["metrics"].get(r)) for r in GRID_ROWS)
            lines.append(
                f"| {c['candidates']} | {c['steps']} | {c['guidance']:g} | {values} | "
                f"{c['seconds_per_minute']:.0f} |"
            )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evaluation", type=Path)
    parser.add_argument("--grid", action="store_true")
    parser.add_argument("--checks", action="store_true", help="every check's raw pass rate")
    parser.add_argument("--before", type=Path, default=None, help="an older evaluation.json")
    parser.add_argument("--cell", default=None, help="CxSxG: this cell instead of the base")
    args = parser.parse_args()
    cell = None
    if args.cell:
        c, s, g = args.cell.split("x")
        cell = {"candidates": int(c), "steps": int(s), "guidance": float(g)}
    doc = json.loads(args.evaluation.read_text())
    before = json.loads(args.before.read_text()) if args.before else None
    base = doc["base_cell"]
    print(
        f"Base cell: {base['candidates']} candidates x {base['steps']} steps x guidance "
        f"{base['guidance']:g}; device: {doc['device']}; command: `{doc['command']}`\n"
    )
    for name, record in doc["sets"].items():
        print("\n".join(set_table(doc, name, record, before, args.checks, cell)))
        print()
        if args.grid:
            print("\n".join(grid_table(record)))
            print()


if __name__ == "__main__":
    main()
