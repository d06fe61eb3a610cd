"""The ``cc-motiongen evaluate`` command: options in, ``evaluation.json`` and ``.html`` out.

Registered in cli.py. The work is in evaluation/evaluate.py (one evaluation) and
evaluation/cv.py (``--cv K``: one model per track- or style-disjoint fold); this module parses
options, writes the two files and prints where they are.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from cc_motiongen.cli_options import ModelOption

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
    from cc_motiongen.evaluation.options import build_options, write_outputs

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
            typer.echo(f"preempted: {exc}", err=True)
            raise typer.Exit(exc.exit_code) from exc
    else:
        from cc_motiongen.evaluation.evaluate import run_evaluation

        doc = run_evaluation(opts, settings)
    for line in write_outputs(doc, out):
        typer.echo(line)
