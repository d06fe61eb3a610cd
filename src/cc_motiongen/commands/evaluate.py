"""The ``cc-motiongen evaluate`` command: options in, ``evaluation.json`` and ``.html`` out.

The work is in evaluation/evaluate.py (one evaluation) and evaluation/cv.py (``--cv K``: one
model per track- or style-disjoint fold); this module parses the options
(:func:`build_options`: the command's strings as an :class:`EvaluateOptions`, errors naming
the flag; ``--quick`` is one cell (4 candidates x 10 steps x guidance 2.5), 3 phrases, 2
held-out tracks and no ablations), writes ``evaluation.json`` (strict JSON) and
``evaluation.html`` (:func:`write_outputs`) and prints the headline and where they are.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from cc_motiongen.commands.options import ModelOption, echo
from cc_motiongen.errors import ConfigError

if TYPE_CHECKING:
    from cc_motiongen.evaluation.document import EvaluationDoc, Metric
    from cc_motiongen.evaluation.evaluate import EvaluateOptions

QUICK_PHRASES = 3
QUICK_TRACKS = 2
HEADLINE = ("raw_pass_rate", "selected_pass_rate", "musicality", "bas_music_to_motion", "fid_k")

AblationsOption = Annotated[
    str,
    typer.Option(
        "--ablations",
        help="Comma list of no-ranking, no-sanity, thresholds-x0.75, thresholds-x1.5, "
        "no-refinement, guidance-0; 'all' or 'none'.",
    ),
]
GridOption = Annotated[
    str | None,
    typer.Option(
        "--grid",
        help="CANDIDATES x STEPS x GUIDANCE lists (default 1,4,16x10,20,50x0,2.5).",
    ),
]
CompareOption = Annotated[
    list[str] | None,
    typer.Option(
        "--compare",
        help="NAME=MODEL_DIR: a model trained without a part (configs/ablation-*.yaml), "
        "evaluated at the base cell beside the main model; repeatable.",
    ),
]


def evaluate_command(
    out: Annotated[Path, typer.Option("--out", help="Folder for evaluation.json/.html.")],
    model: ModelOption = None,
    audio_dir: Annotated[
        Path | None, typer.Option("--audio-dir", help="A folder of music files (no ground truth).")
    ] = None,
    data: Annotated[
        str | None,
        typer.Option(
            "--data",
            help="A corpus with motion, or 'builtin' (held-out built-in tracks: the default "
            "without --audio-dir).",
        ),
    ] = None,
    grid: GridOption = None,
    ablations: AblationsOption = "all",
    seeds: Annotated[str, typer.Option("--seeds", help="Comma list of sampling seeds.")] = "0",
    phrases: Annotated[
        int, typer.Option("--phrases", min=1, help="Phrases per set at most (round-robin).")
    ] = 12,
    quick: Annotated[
        bool, typer.Option("--quick", help="One cell (4 x 10 x 2.5), 3 phrases, no ablations.")
    ] = False,
    compare: CompareOption = None,
    cv: Annotated[
        int | None, typer.Option("--cv", min=2, help="K-fold cross-validation on --data.")
    ] = None,
    cv_by: Annotated[str, typer.Option("--cv-by", help="track or style.")] = "track",
    config: Annotated[
        Path | None, typer.Option("--config", help="Settings file (training config for --cv).")
    ] = None,
) -> None:
    """Evaluate a model: a grid of candidates x steps x guidance, ablations, metrics
    that selection does not optimise (BAS, FID_k, FID_g, Div) with bootstrap 95 % intervals;
    writes OUT/evaluation.json and OUT/evaluation.html."""
    from cc_motiongen.config import load_settings

    settings = load_settings(config)
    opts = build_options(
        out=out,
        model=model,
        audio_dir=audio_dir,
        data=data,
        grid=grid,
        ablations=ablations,
        seeds=seeds,
        phrases=phrases,
        quick=quick,
        compare=compare or [],
        command=" ".join(["cc-motiongen", *sys.argv[1:]]),
    )
    if cv is not None:
        from cc_motiongen.evaluation.cross import cross_validate
        from cc_motiongen.evaluation.cv import FoldPreempted

        try:
            doc = cross_validate(opts, settings, k=cv, by=cv_by)
        except FoldPreempted as exc:  # the fold's checkpoint is kept: the next call resumes
            echo(f"preempted: {exc}", err=True)
            raise typer.Exit(exc.exit_code) from exc
    else:
        from cc_motiongen.evaluation.evaluate import run_evaluation

        doc = run_evaluation(opts, settings)
    for line in write_outputs(doc, out):
        echo(line)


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
    from cc_motiongen.evaluation.cells import ABLATIONS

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
    from cc_motiongen.evaluation.evaluate import DEFAULT_GRID, QUICK_GRID, EvaluateOptions, Grid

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


def write_outputs(doc: EvaluationDoc, out: Path) -> list[str]:
    """Write ``evaluation.json`` (from the record) and ``evaluation.html`` under ``out``; the
    lines to print."""
    from cc_motiongen.evaluation.page import write_evaluation_html
    from cc_motiongen.output.folder import write_json

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "evaluation.json", doc.to_json())
    write_evaluation_html(doc, out / "evaluation.html")
    return [*headline_lines(doc), f"wrote {out}/evaluation.json, {out}/evaluation.html"]


def headline_lines(doc: EvaluationDoc) -> list[str]:
    """One line per set: the base cell's headline metrics with intervals."""
    lines = []
    for name, record in doc.sets.items():
        cell = next(
            (c for c in record.cells if c.ablation is None and c.key == doc.base_cell),
            record.cells[0] if record.cells else None,
        )
        if cell is None:
            continue
        parts = [f"{k} {_fmt(cell.metrics.get(k))}" for k in HEADLINE]
        lines.append(f"{name} ({record.n_phrases} phrases): " + ", ".join(parts))
    return lines


def _fmt(m: Metric | None) -> str:
    if m is None or m.value is None:
        return "-"
    low, high = m.low, m.high
    interval = f" [{low:.3g}, {high:.3g}]" if low is not None and high is not None else ""
    return f"{m.value:.3g}{interval}"
