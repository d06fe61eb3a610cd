"""From returned motions to the metrics of a cell, each with n and a bootstrap 95 % interval.

Per phrase (averaged over seeds first, so a phrase counts once): the raw pass rate of the
candidates and of every sanity check, whether the returned motion passes and was refined, its
musicality against its own music (and each component), against mismatched music (another
track's or file's phrase), the single unselected candidate 0's musicality, the unconditional
(guidance 0) sibling cell's, the Beat Alignment Score both ways, and the diversity of the
candidates. Per set: FID_k / FID_g of the returned motions against ground truth (the set's own,
paired by phrase, or the reference set) and Div_k / Div_g across phrases. Features are z-scored
with the reference set's statistics, so figures compare across sets, cells and models.

Intervals: per-phrase metrics take a percentile bootstrap of the mean over phrases; set metrics
resample the phrases (the seeds of a phrase travel together; paired ground truth with them).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from cc_motiongen.evaluation.motion_features import (
    GEOMETRIC_STD_FLOOR,
    KINETIC_STD_FLOOR,
    phrase_features,
)
from cc_motiongen.evaluation.stats import (
    Estimate,
    bootstrap_frechet,
    bootstrap_mean,
    bootstrap_statistic,
    diversity,
    frechet_distance,
    member_rows,
)
from cc_motiongen.types import AudioCondition, SanityReport
from cc_motiongen.validation.beats import beat_alignment_batch
from cc_motiongen.validation.musicality import MusicalityScorer

SPACES = ("k", "g")  # kinetic, geometric
FLOORS = {"k": KINETIC_STD_FLOOR, "g": GEOMETRIC_STD_FLOOR}


@dataclass(frozen=True)
class FeatureScale:
    """Mean and std (floored per feature) of the reference set's features: the z-scoring of
    every set."""

    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray]

    @classmethod
    def of(cls, motions: Sequence[np.ndarray], fps: float) -> FeatureScale:
        feats = dict(zip(SPACES, phrase_features(motions, fps), strict=True))
        return cls(
            {s: f.mean(axis=0) for s, f in feats.items()},
            {s: np.maximum(f.std(axis=0), FLOORS[s]) for s, f in feats.items()},
        )

    def z(self, motions: Sequence[np.ndarray], fps: float) -> dict[str, np.ndarray]:
        """``{"k": (n, 12), "g": (n, 11)}`` z-scored features of motions of any lengths."""
        feats = dict(zip(SPACES, phrase_features(motions, fps), strict=True))
        return {s: (f - self.mean[s]) / self.std[s] for s, f in feats.items()}


@dataclass(frozen=True)
class Scoring:
    """What scores a motion against music: the scorer, BAS sigma, the motion fps."""

    scorer: MusicalityScorer
    bas_sigma: float
    fps: float

    def musicality(self, motion: np.ndarray, condition: AudioCondition) -> dict[str, float]:
        """``{"musicality": total, "musicality.<component>": ...}`` of one motion."""
        score = self.scorer.score_batch(motion[None], self.fps, condition)[0]
        return {"musicality": score.total} | {
            f"musicality.{k}": v for k, v in score.components.items()
        }

    def bas(self, motion: np.ndarray, condition: AudioCondition) -> dict[str, float]:
        bas = beat_alignment_batch(motion[None], self.fps, condition, self.bas_sigma)[0]
        return {
            "bas_music_to_motion": bas.music_to_motion,
            "bas_motion_to_music": bas.motion_to_music,
        }


def check_pass_rates(reports: Sequence[SanityReport], names: Sequence[str]) -> dict[str, float]:
    """``raw_pass_rate`` and ``raw_pass_rate.<check>`` (NaN where every report skipped it)."""
    rates = {"raw_pass_rate": float(np.mean([r.passed for r in reports]))}
    for k, name in enumerate(names):
        seen = [bool(r.checks[k].passed) for r in reports if r.checks[k].passed is not None]
        rates[f"raw_pass_rate.{name}"] = float(np.mean(seen)) if seen else float("nan")
    return rates


def mean_rows(rows: Sequence[dict[str, float]]) -> dict[str, float]:
    """Key-wise mean of dicts (a key missing from a row counts as NaN there)."""
    keys = sorted({k for row in rows for k in row})
    with warnings.catch_warnings():  # a key NaN in every row stays NaN (reported as null)
        warnings.simplefilter("ignore", RuntimeWarning)
        return {k: float(np.nanmean([row.get(k, np.nan) for row in rows])) for k in keys}


def phrase_estimates(per_phrase: Sequence[dict[str, float]], seed: int) -> dict[str, Estimate]:
    """A bootstrap mean over phrases of every per-phrase metric."""
    keys = sorted({k for row in per_phrase for k in row})
    return {
        k: bootstrap_mean(np.array([row.get(k, np.nan) for row in per_phrase]), seed=seed)
        for k in keys
    }


def set_estimates(
    generated: Sequence[Sequence[np.ndarray]],
    truth: Sequence[np.ndarray] | None,
    reference: dict[str, np.ndarray],
    scale: FeatureScale,
    fps: float,
    seed: int,
) -> dict[str, Estimate]:
    """FID_k, FID_g (against the phrases' ``truth``, paired, else the ``reference`` features)
    and Div_k, Div_g of the returned motions; ``generated[i]`` holds phrase i's motions (one
    per seed)."""
    owner = np.concatenate([np.full(len(g), i) for i, g in enumerate(generated)])
    gen = scale.z([m for g in generated for m in g], fps)
    real = None if truth is None else scale.z(truth, fps)
    out: dict[str, Estimate] = {}
    for space in SPACES:
        paired = None if real is None else real[space]
        fid, div = _set_statistics(gen[space], owner, paired, reference[space])
        if len(owner) == len(generated):  # one seed: the vectorised bootstrap (rows = phrases)
            target = reference[space] if paired is None else paired
            out[f"fid_{space}"] = bootstrap_frechet(
                gen[space], target, seed=seed, paired=paired is not None
            )
        else:  # the seeds of a phrase are resampled together
            est = bootstrap_statistic(fid, len(generated), seed=seed, interval="normal")
            out[f"fid_{space}"] = replace(est, low=max(est.low, 0.0))  # a distance is >= 0
        out[f"div_{space}"] = bootstrap_statistic(div, len(generated), seed=seed)
    return out


def _set_statistics(
    gen: np.ndarray, owner: np.ndarray, real: np.ndarray | None, reference: np.ndarray
) -> tuple[Callable[[np.ndarray], float], Callable[[np.ndarray], float]]:
    """FID and Div of the generated rows of the phrases in an index array (bootstrap-ready):
    ``owner[r]`` is the phrase of row ``r``; paired ``real`` rows are resampled with them."""
    members = [np.flatnonzero(owner == i) for i in range(int(owner.max()) + 1)]
    rows = functools.partial(member_rows, members)

    def fid(idx: np.ndarray) -> float:
        return frechet_distance(gen[rows(idx)], reference if real is None else real[idx])

    def div(idx: np.ndarray) -> float:
        return diversity(gen[rows(idx)])

    return fid, div


def candidate_diversity(candidates: np.ndarray, scale: FeatureScale, fps: float) -> float:
    """Div_k among the candidates of one phrase ``(N, F, 25)`` (NaN for N < 2 or non-finite)."""
    finite = [m for m in candidates if np.isfinite(m).all()]
    if len(finite) < 2:
        return float("nan")
    return diversity(scale.z(finite, fps)["k"])
