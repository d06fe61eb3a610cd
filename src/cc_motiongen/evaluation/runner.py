"""One evaluation set through the grid: draws, selections, metrics, the set's JSON record.

:func:`evaluate_set` draws once per (seed, steps, guidance) for every candidate count
(evaluation/draws.py), selects every cell and ablation from those draws (evaluation/cells.py)
and summarises each cell (evaluation/summary.py). Each cell with guidance ``g`` is paired with
its unconditional sibling (same candidates and steps, guidance 0) for
``musicality_unconditional``; the sibling is computed even when the grid lacks it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from cc_motiongen.config import SamplingConfig
from cc_motiongen.evaluation.body import BodyContext
from cc_motiongen.evaluation.cells import Cell, Outcome, Selectors
from cc_motiongen.evaluation.document import (
    CellKey,
    CellRecord,
    MeasuresRecord,
    Metrics,
    ProxyRecord,
    SetRecord,
    SkippedFile,
    Values,
    metrics_of,
)
from cc_motiongen.evaluation.draws import draw_phrases
from cc_motiongen.evaluation.proxy import proxy_record
from cc_motiongen.evaluation.ratios import median_ratios
from cc_motiongen.evaluation.sets import EvalPhrase, EvalSet
from cc_motiongen.evaluation.summary import (
    FeatureScale,
    Scoring,
    candidate_diversity,
    check_pass_rates,
    mean_rows,
    phrase_estimates,
    set_estimates,
)
from cc_motiongen.inference.draw import Drawn
from cc_motiongen.inference.generation import sampling_with
from cc_motiongen.validation.sanity import CHECK_NAMES

BOOTSTRAP_SEED = 0
SECONDS_PER_MINUTE = 60.0


@dataclass(frozen=True)
class SetContext:
    """What every set is evaluated with."""

    selectors: Selectors
    sampling: SamplingConfig  # the user's sampling section (seed replaced per run)
    seeds: tuple[int, ...]
    scale: FeatureScale  # the reference set's feature statistics
    reference: dict[str, np.ndarray]  # z-scored reference features per space
    phrase_batch: int
    progress: bool
    body: BodyContext | None = None  # body-space metrics of the decoded motion (None: off)
    reference_motions: tuple[np.ndarray, ...] = ()  # what the ratios compare with, no truth

    @property
    def scoring(self) -> Scoring:
        sampler = self.selectors.shipped
        return Scoring(sampler.assessor.scorer, sampler.assessor.bas_sigma, sampler.fps)


def unconditional(cell: Cell) -> Cell:
    """The guidance-0 sibling of a cell (the unconditional model, no ablation)."""
    return Cell(cell.candidates, cell.steps, 0.0, None)


def mismatched(phrases: Sequence[EvalPhrase]) -> list[int | None]:
    """For every phrase, the next phrase of another group (track or file), else of the same
    group at another position, else None (a set of one phrase)."""
    out: list[int | None] = []
    n = len(phrases)
    for i, phrase in enumerate(phrases):
        order = [(i + k) % n for k in range(1, n)]
        other = [j for j in order if phrases[j].group != phrase.group]
        out.append((other or order)[0] if order else None)
    return out


def draw_all(ctx: SetContext, eset: EvalSet, cells: Sequence[Cell]) -> dict[Any, list[Drawn]]:
    """Draws per (seed, steps, guidance), each for every candidate count that uses it."""
    counts: dict[tuple[int, float], set[int]] = {}
    for cell in cells:
        counts.setdefault(cell.draw_key, set()).add(cell.candidates)
    phrases = list(eset.phrases)
    draws = {}
    jobs = [(seed, key) for seed in ctx.seeds for key in sorted(counts)]
    bar = tqdm(jobs, desc=f"evaluate {eset.name}: draw", disable=not ctx.progress, unit="cell")
    for seed, (steps, guidance) in bar:
        sampling = sampling_with(ctx.sampling, steps=steps, guidance_scale=guidance, seed=seed)
        draws[seed, (steps, guidance)] = draw_phrases(
            ctx.selectors.shipped,
            phrases,
            sorted(counts[steps, guidance]),
            sampling,
            ctx.phrase_batch,
        )
    return draws


def evaluate_set(ctx: SetContext, eset: EvalSet, cells: Sequence[Cell], base: Cell) -> SetRecord:
    """The set's record of ``evaluation.json`` (docs/evaluation.md has the contract)."""
    wanted = list(dict.fromkeys([*cells, *(unconditional(c) for c in cells)]))
    draws = draw_all(ctx, eset, wanted)
    outcomes: dict[tuple[Cell, int, int], Outcome] = {}
    bar = tqdm(wanted, desc=f"evaluate {eset.name}: select", disable=not ctx.progress)
    for cell in bar:
        for seed in ctx.seeds:
            for i, phrase in enumerate(eset.phrases):
                d = draws[seed, cell.draw_key][i]
                outcomes[cell, seed, i] = ctx.selectors.outcome(cell, d, phrase, seed * 7919 + i)
    records = tuple(cell_record(ctx, eset, cell, draws, outcomes) for cell in cells)
    fps = ctx.selectors.shipped.fps
    return SetRecord(
        source=eset.source,
        n_phrases=len(eset.phrases),
        music_s=round(eset.music_s(fps), 3),
        has_ground_truth=eset.has_ground_truth,
        fid_against="ground truth of this set" if eset.has_ground_truth else "reference",
        skipped=tuple(SkippedFile(s.file, s.reason) for s in eset.skipped),
        ground_truth=ground_truth_record(ctx, eset) if eset.has_ground_truth else None,
        measures=measures_record(ctx, eset, draws[ctx.seeds[0], base.draw_key], base),
        proxy_validation=proxy_validation(ctx, eset, draws[ctx.seeds[0], base.draw_key], base),
        cells=records,
    )


def proxy_validation(
    ctx: SetContext, eset: EvalSet, draws: list[Drawn], base: Cell
) -> ProxyRecord | None:
    """Do the latent proxies follow the decoded body (evaluation/proxy.py)? None without body."""
    if ctx.body is None:
        return None
    sampler = ctx.selectors.shipped
    return proxy_record(
        ctx.body.decoder,
        sampler.assessor.scorer,
        sampler.assessor.checker,
        ctx.body.bounds,
        eset.phrases,
        draws,
        base.candidates,
        BOOTSTRAP_SEED,
    )


def cell_record(
    ctx: SetContext,
    eset: EvalSet,
    cell: Cell,
    draws: dict[Any, list[Drawn]],
    outcomes: dict[tuple[Cell, int, int], Outcome],
) -> CellRecord:
    """One cell: per-phrase metrics (seeds averaged), set metrics, time."""
    scoring, other = ctx.scoring, mismatched(eset.phrases)
    rows, returned, seconds = [], [], 0.0
    for i, phrase in enumerate(eset.phrases):
        per_seed = []
        for seed in ctx.seeds:
            out = outcomes[cell, seed, i]
            raw = draws[seed, cell.draw_key][i].motions
            per_seed.append(phrase_row(ctx, phrase, out, raw[: cell.candidates], other[i], eset))
            per_seed[-1]["musicality_unconditional"] = scoring.musicality(
                outcomes[unconditional(cell), seed, i].motion, phrase.condition
            )["musicality"]
        rows.append(mean_rows(per_seed))
        returned.append([outcomes[cell, s, i].motion for s in ctx.seeds])
        seconds += float(np.mean([outcomes[cell, s, i].seconds for s in ctx.seeds]))
    truth = (
        [p.truth for p in eset.phrases if p.truth is not None] if eset.has_ground_truth else None
    )
    fps = scoring.fps
    metrics = phrase_estimates(rows, BOOTSTRAP_SEED)
    metrics |= set_estimates(
        returned,
        truth,
        ctx.reference,
        ctx.scale,
        fps,
        BOOTSTRAP_SEED,  # type: ignore[arg-type]
    )
    if ctx.body is not None:
        metrics |= ctx.body.set_estimates(returned, BOOTSTRAP_SEED)
    paired = truth is not None
    against = truth if truth is not None else list(ctx.reference_motions)
    if against:
        metrics |= median_ratios(returned, against, fps, BOOTSTRAP_SEED, paired)
    minutes = eset.music_s(fps) / SECONDS_PER_MINUTE
    return CellRecord(
        candidates=cell.candidates,
        steps=cell.steps,
        guidance=cell.guidance,
        ablation=cell.ablation,
        wall_s=round(seconds, 3),
        seconds_per_minute=round(seconds / minutes, 3),
        metrics=metrics_of(metrics),
    )


def phrase_row(
    ctx: SetContext,
    phrase: EvalPhrase,
    out: Outcome,
    raw: np.ndarray,
    other: int | None,
    eset: EvalSet,
) -> dict[str, float]:
    """Every per-phrase metric of one outcome (one seed)."""
    scoring = ctx.scoring
    row = check_pass_rates(out.raw, CHECK_NAMES)
    row["selected_pass_rate"] = float(out.passed)
    row["refined_fraction"] = float(out.refined)
    row |= scoring.musicality(out.motion, phrase.condition)
    row |= scoring.bas(out.motion, phrase.condition)
    row["musicality_single"] = scoring.musicality(raw[0], phrase.condition)["musicality"]
    mismatch = None if other is None else eset.phrases[other].condition
    if mismatch is not None:
        row["musicality_mismatched"] = scoring.musicality(out.motion, mismatch)["musicality"]
    if ctx.body is not None:
        row |= ctx.body.row(out.motion, phrase.condition, mismatch)
    row["div_k_candidates"] = candidate_diversity(raw, ctx.scale, scoring.fps)
    return row


def ground_truth_record(ctx: SetContext, eset: EvalSet) -> Metrics:
    """The set's ground truth measured like a cell's returned motion."""
    scoring, assessor = ctx.scoring, ctx.selectors.shipped.assessor
    rows = []
    for i, phrase in zip(mismatched(eset.phrases), eset.phrases, strict=True):
        assert phrase.truth is not None
        report = assessor.check(phrase.truth[None], phrase.condition)
        rows.append(
            check_pass_rates(report, CHECK_NAMES)
            | scoring.musicality(phrase.truth, phrase.condition)
            | scoring.bas(phrase.truth, phrase.condition)
        )
        if ctx.body is not None:
            other = None if i is None else eset.phrases[i].condition
            rows[-1] |= ctx.body.row(phrase.truth, phrase.condition, other)
    metrics = phrase_estimates(rows, BOOTSTRAP_SEED)
    truth = [[p.truth] for p in eset.phrases if p.truth is not None]
    metrics |= set_estimates(truth, None, ctx.reference, ctx.scale, scoring.fps, BOOTSTRAP_SEED)
    if ctx.body is not None:
        metrics |= ctx.body.set_estimates(truth, BOOTSTRAP_SEED)
    metrics |= median_ratios(truth, [t[0] for t in truth], scoring.fps, BOOTSTRAP_SEED, True)
    return metrics_of(metrics)


def measures_record(
    ctx: SetContext, eset: EvalSet, draws: list[Drawn], base: Cell
) -> MeasuresRecord:
    """The constraint measures of every raw candidate of the base cell (first seed) and of
    ground truth, with the thresholds: the histograms of the page."""
    sampler = ctx.selectors.shipped
    generated: dict[str, list[float | None]] = {}
    truth: dict[str, list[float | None]] = {}
    for phrase, d in zip(eset.phrases, draws, strict=True):
        tempo = phrase.condition.tempo
        _extend(
            generated,
            sampler.assessor.checker.measure(d.motions[: base.candidates], sampler.fps, tempo),
        )
        if phrase.truth is not None:
            _extend(truth, sampler.assessor.checker.measure(phrase.truth[None], sampler.fps, tempo))
    return MeasuresRecord(
        thresholds=dict(sampler.assessor.checker.thresholds()),
        cell=CellKey(base.candidates, base.steps, base.guidance),
        generated=_values(generated),
        ground_truth=_values(truth) if eset.has_ground_truth else None,
    )


def _values(values: dict[str, list[float | None]]) -> Values:
    return {name: tuple(v) for name, v in values.items()}


def _extend(into: dict[str, list[float | None]], values: dict[str, np.ndarray]) -> None:
    for name, v in values.items():
        if name != "finite":
            into.setdefault(name, []).extend(x if np.isfinite(x) else None for x in v.tolist())
