"""``cc-motiongen evaluate`` without its parsing: sets, grid, reference, the evaluation document.

:func:`run_evaluation` loads the model, builds the evaluation sets (``--audio-dir``, ``--data``,
else held-out built-in tracks), the reference set and its feature statistics, evaluates every
set over the grid's cells and the ablations (and the ``--compare`` models at the base cell) and
returns the document that ``evaluation.json`` holds (``evaluation.document.EvaluationDoc``;
what it means in docs/evaluation.md).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from cc_motiongen.checkpoint.exported import LoadedModel, load_model
from cc_motiongen.config import Settings
from cc_motiongen.device import capabilities, resolve_device
from cc_motiongen.errors import ConfigError
from cc_motiongen.evaluation.body import BodyContext, build_body_context
from cc_motiongen.evaluation.cells import ABLATIONS, Cell, Selectors
from cc_motiongen.evaluation.document import CellKey, EvaluationDoc
from cc_motiongen.evaluation.reference import build_reference, mocap_at
from cc_motiongen.evaluation.runner import SetContext, evaluate_set
from cc_motiongen.evaluation.sets import (
    HELD_OUT_SEED,
    EvalSet,
    audio_dir_set,
    data_set,
    held_out_corpus,
)
from cc_motiongen.evaluation.summary import FeatureScale
from cc_motiongen.inference.generation import resolve_model

BUILTIN = "builtin"  # --data builtin: held-out built-in tracks
CORPORA = "corpora"  # under --out: the held-out and reference corpora, built once


@dataclass(frozen=True)
class Grid:
    """Candidate counts x DDIM steps x guidance scales."""

    candidates: tuple[int, ...]
    steps: tuple[int, ...]
    guidance: tuple[float, ...]

    @classmethod
    def parse(cls, text: str) -> Grid:
        """``"1,4,16x10,20,50x0,2.5"``: three comma lists joined by ``x``."""
        parts = text.lower().split("x")
        try:
            if len(parts) != 3:
                raise ValueError(text)
            c, s, g = ([v for v in p.split(",") if v.strip()] for p in parts)
            grid = cls(tuple(map(int, c)), tuple(map(int, s)), tuple(map(float, g)))
        except ValueError as exc:
            raise ConfigError(
                "bad grid",
                key="--grid",
                expected="CANDIDATES x STEPS x GUIDANCE, e.g. 1,4,16x10,20,50x0,2.5",
                found=text,
            ) from exc
        if (
            not (grid.candidates and grid.steps and grid.guidance)
            or min(grid.candidates + grid.steps) < 1
            or min(grid.guidance) < 0
            or not all(math.isfinite(g) for g in grid.guidance)
        ):
            raise ConfigError(
                "grid values out of range",
                key="--grid",
                expected=">= 1 candidates and steps, finite guidance >= 0, none empty",
                found=text,
            )
        return grid

    def cells(self) -> list[Cell]:
        return [
            Cell(n, s, g)
            for n, s, g in itertools.product(self.candidates, self.steps, self.guidance)
        ]


DEFAULT_GRID = Grid((1, 4, 16), (10, 20, 50), (0.0, 2.5))
QUICK_GRID = Grid((4,), (10,), (2.5,))


@dataclass(frozen=True)
class EvaluateOptions:
    out: Path
    model: Path | None = None
    audio_dir: Path | None = None
    data: str | None = None
    grid: Grid = DEFAULT_GRID
    ablations: tuple[str, ...] = ABLATIONS
    seeds: tuple[int, ...] = (0,)
    max_phrases: int | None = 12
    held_out_tracks: int = 6
    compare: tuple[tuple[str, Path], ...] = ()
    phrase_batch: int = 64
    progress: bool = True
    command: str = "cc-motiongen evaluate"
    tracks: tuple[str, ...] | None = None  # restrict --data to these tracks (a CV fold)
    body: bool = True  # decode and measure the body (evaluation/body.py, evaluation/proxy.py)


def base_cell(grid: Grid, settings: Settings) -> Cell:
    """The cell ablations modify: the most candidates, the configured steps and guidance when
    the grid has them (else its largest)."""
    s = settings.sampling
    steps = s.steps if s.steps in grid.steps else max(grid.steps)
    guidance = s.guidance_scale if s.guidance_scale in grid.guidance else max(grid.guidance)
    return Cell(max(grid.candidates), steps, guidance)


def all_cells(grid: Grid, ablations: Sequence[str], base: Cell) -> list[Cell]:
    unknown = [a for a in ablations if a not in ABLATIONS]
    if unknown:
        raise ConfigError(
            "unknown ablation", key="--ablations", expected=", ".join(ABLATIONS), found=unknown
        )
    return grid.cells() + [Cell(base.candidates, base.steps, base.guidance, a) for a in ablations]


def evaluation_sets(opts: EvaluateOptions, settings: Settings, fps: float) -> list[EvalSet]:
    """``--audio-dir`` and/or ``--data`` (``builtin``: held-out built-in tracks, the default
    when neither is given)."""
    sets = []
    if opts.data is not None or opts.audio_dir is None:
        builtin = opts.data in (None, BUILTIN)
        root = (
            opts.data
            if not builtin
            else str(
                held_out_corpus(
                    opts.out / CORPORA / "held-out", settings, opts.held_out_tracks, HELD_OUT_SEED
                )
            )
        )
        assert root is not None
        sets.append(data_set(root, settings, fps, opts.max_phrases, opts.tracks))
    if opts.audio_dir is not None:
        sets.append(audio_dir_set(opts.audio_dir, settings, fps, opts.max_phrases))
    return sets


def context_for(
    loaded: LoadedModel,
    settings: Settings,
    opts: EvaluateOptions,
    scale: FeatureScale,
    reference: dict[str, np.ndarray],
    body: BodyContext | None = None,
    reference_motions: tuple[np.ndarray, ...] = (),
) -> SetContext:
    return SetContext(
        Selectors(loaded, settings),
        settings.sampling,
        opts.seeds,
        scale,
        reference,
        opts.phrase_batch,
        opts.progress,
        body,
        reference_motions=reference_motions,
    )


def run_evaluation(opts: EvaluateOptions, settings: Settings) -> EvaluationDoc:
    """The evaluation document (``evaluation.json``) of ``opts``."""
    start = time.perf_counter()
    device = resolve_device(settings.device)
    loaded = load_model(resolve_model(opts.model), device=device)
    data_settings = loaded.settings  # corpora at the model's fps and audio analysis
    sets = evaluation_sets(opts, data_settings, loaded.settings.motion.fps)
    ref = build_reference(opts.out / CORPORA / "reference", data_settings)
    scale = FeatureScale.of(ref.motions, ref.fps)
    reference = scale.z(ref.motions, ref.fps)
    base = base_cell(opts.grid, settings)
    cells = all_cells(opts.grid, opts.ablations, base)
    fps = loaded.settings.motion.fps
    body = build_body_context(fps, mocap_at(fps)) if opts.body else None
    ctx = context_for(loaded, settings, opts, scale, reference, body, ref.motions)
    records = {eset.name: evaluate_set(ctx, eset, cells, base) for eset in sets}
    for name, folder in opts.compare:
        other = load_model(resolve_model(folder), device=device)
        octx = context_for(other, settings, opts, scale, reference, body, ref.motions)
        for eset in sets:
            record = evaluate_set(octx, eset, [base], base).cells[0]
            compared = replace(record, ablation=f"model:{name}")
            records[eset.name] = replace(
                records[eset.name], cells=(*records[eset.name].cells, compared)
            )
    sampler = ctx.selectors.shipped
    return EvaluationDoc(
        model=str(loaded.source),
        compare={name: str(folder) for name, folder in opts.compare},
        device=capabilities(device.split(":")[0]).describe(),
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        command=opts.command,
        grid=(opts.grid.candidates, opts.grid.steps, opts.grid.guidance),
        base_cell=CellKey(base.candidates, base.steps, base.guidance),
        ablations=opts.ablations,
        seeds=opts.seeds,
        bas_sigma_s=sampler.assessor.bas_sigma,
        bas_fps=sampler.fps,
        reference=ref.description,
        reference_phrases=len(ref.motions),
        body_reference=None if body is None else body.reference.description,
        sets=records,
        wall_s=round(time.perf_counter() - start, 1),
    )
