"""``cc-motiongen evaluate``'s options as an :class:`EvaluateOptions`, and its two output files.

:func:`build_options` turns the command's strings into typed options with errors that name the
flag; ``--quick`` is one cell (4 candidates x 10 steps x guidance 2.5), 3 phrases, 2 held-out
tracks and no ablations. :func:`write_outputs` writes ``evaluation.json`` (strict JSON) and
``evaluation.html`` and returns the lines the command prints.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cc_motiongen.errors import ConfigError
from cc_motiongen.evaluation.cells import ABLATIONS
from cc_motiongen.evaluation.evaluate import DEFAULT_GRID, QUICK_GRID, EvaluateOptions, Grid
from cc_motiongen.output.folder import write_json

QUICK_PHRASES = 3
QUICK_TRACKS = 2
HEADLINE = ("raw_pass_rate", "selected_pass_rate", "musicality", "bas_music_to_motion", "fid_k")


def parse_list(text: str, kind: type, key: str) -> tuple[Any, ...]:
    try:
        values = tuple(kind(v) for v in text.split(",") if v.strip())
    except ValueError as exc:
        raise ConfigError(
            "bad list", key=key, expected=f"comma list of {kind.__name__}", found=text
        ) from exc
    if not values:
        raise ConfigError("empty list", key=key, expected="at least one value", found=text)
    return values


def parse_ablations(text: str) -> tuple[str, ...]:
    if text.strip() == "all":
        return ABLATIONS
    if text.strip() == "none":
        return ()
    return parse_list(text, str, "--ablations")


def parse_compare(items: Sequence[str]) -> tuple[tuple[str, Path], ...]:
    pairs = []
    for item in items:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise ConfigError(
                "bad --compare", key="--compare", expected="NAME=MODEL_DIR", found=item
            )
        pairs.append((name, Path(folder)))
    return tuple(pairs)


def build_options(
    *,
    out: Path,
    model: Path | None,
    audio_dir: Path | None,
    data: str | None,
    grid: str | None,
    ablations: str,
    seeds: str,
    phrases: int,
    quick: bool,
    compare: Sequence[str],
    command: str,
) -> EvaluateOptions:
    """Typed options of the command (``--quick`` replaces grid, phrases and ablations)."""
    return EvaluateOptions(
        out=out,
        model=model,
        audio_dir=audio_dir,
        data=data,
        grid=QUICK_GRID if quick else (Grid.parse(grid) if grid else DEFAULT_GRID),
        ablations=() if quick else parse_ablations(ablations),
        seeds=parse_list(seeds, int, "--seeds"),
        max_phrases=QUICK_PHRASES if quick else phrases,
        held_out_tracks=QUICK_TRACKS if quick else EvaluateOptions.held_out_tracks,
        compare=parse_compare(compare),
        command=command,
    )


def write_outputs(doc: dict[str, Any], out: Path) -> list[str]:
    """Write ``evaluation.json`` and ``evaluation.html`` under ``out``; the lines to print."""
    from cc_motiongen.evaluation.page import write_evaluation_html

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "evaluation.json", doc)
    write_evaluation_html(doc, out / "evaluation.html")
    return [*headline_lines(doc), f"wrote {out}/evaluation.json, {out}/evaluation.html"]


def headline_lines(doc: dict[str, Any]) -> list[str]:
    """One line per set: the base cell's headline metrics with intervals."""
    base = doc.get("base_cell", {})
    lines = []
    for name, record in doc.get("sets", {}).items():
        cell = next(
            (
                c
                for c in record["cells"]
                if c["ablation"] is None and all(c[k] == v for k, v in base.items())
            ),
            record["cells"][0] if record["cells"] else None,
        )
        if cell is None:
            continue
        parts = [f"{k} {_fmt(cell['metrics'].get(k))}" for k in HEADLINE]
        lines.append(f"{name} ({record['n_phrases']} phrases): " + ", ".join(parts))
    return lines


def _fmt(m: dict[str, Any] | None) -> str:
    if not m or m.get("value") is None:
        return "-"
    low, high = m.get("low"), m.get("high")
    interval = f" [{low:.3g}, {high:.3g}]" if low is not None and high is not None else ""
    return f"{m['value']:.3g}{interval}"
