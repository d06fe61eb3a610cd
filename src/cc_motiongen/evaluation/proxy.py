"""Do the latent proxies follow the body? ``proxy_validation`` of a set in ``evaluate``.

The selection layer ranks and filters candidates by what it reads in the latent; a viewer sees
the decoded body. For every phrase of a set, the base cell's candidates (first seed) are
decoded (``evaluation.body.BodyDecoder``) and each proxy is set against its body measure:

* ``musicality_vs_body_bas``: Spearman's rank correlation over a phrase's candidates of the
  musicality score against the decoded body's ``music_to_motion`` BAS, averaged over phrases;
  phrases whose body BAS varies by less than ``MIN_BAS_SPREAD`` across candidates say nothing
  and are left out (``n`` counts those that count);
* ``jerk_vs_body_jitter``: the same of the checker's jerk (its ``jerk_percentile`` measure)
  against the body's jitter (``validation.body_beats.jitter``);
* ``sanity_vs_body``: the Matthews correlation over all candidates of the checker's verdict
  with a body verdict (sliding contacts, the head against the upper torso, floor penetration
  within bounds calibrated on the decoded capture takes: the largest value a capture phrase
  reaches plus ``body.BODY_MARGINS``); null when either verdict is the same for every candidate.

Each is ``{value, low, high, n}`` with a bootstrap interval over phrases; the per-candidate
pairs are kept for the page's scatter plots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from cc_motiongen.evaluation.body import BodyDecoder, verdict_measures
from cc_motiongen.evaluation.document import Metric, ProxyPoints, ProxyRecord
from cc_motiongen.evaluation.sets import EvalPhrase
from cc_motiongen.evaluation.stats import Estimate, bootstrap_mean, bootstrap_statistic
from cc_motiongen.inference.draw import Drawn
from cc_motiongen.render.smpl import smpl24_joints
from cc_motiongen.types import SanityReport
from cc_motiongen.validation.body_beats import body_beats, jitter
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

MIN_BAS_SPREAD = 0.02


@dataclass(frozen=True)
class CandidatePairs:
    """One phrase's candidates: each proxy beside its body measure."""

    musicality: np.ndarray  # (N,)
    body_bas: np.ndarray
    jerk: np.ndarray
    body_jitter: np.ndarray
    sanity_pass: np.ndarray  # (N,) bool
    body_pass: np.ndarray


def phrase_pairs(
    decoder: BodyDecoder,
    scorer: MusicalityScorer,
    checker: SanityChecker,
    bounds: dict[str, float],
    phrase: EvalPhrase,
    candidates: np.ndarray,
    reports: Sequence[SanityReport],
) -> CandidatePairs:
    """Proxies and body measures of one phrase's ``(N, F, 25)`` candidates and their sanity
    ``reports`` (as drawn)."""
    fps, cond = decoder.fps, phrase.condition
    scores = scorer.score_batch(candidates, fps, cond)
    measures = checker.measure(candidates, fps, cond.tempo)
    bas, shake, body_ok = [], [], []
    for z in candidates:
        decoded = decoder.decoded(z)
        smpl = smpl24_joints(decoded.joints, decoded.skeleton)
        bas.append(body_beats(smpl, fps, cond.beat_times).music_to_motion)
        shake.append(jitter(smpl, fps))
        v = verdict_measures(decoded)
        body_ok.append(all(v[k] <= bounds[k] for k in bounds))
    return CandidatePairs(
        musicality=np.array([s.total for s in scores]),
        body_bas=np.array(bas),
        jerk=np.asarray(measures["jerk_percentile"], dtype=np.float64),
        body_jitter=np.array(shake),
        sanity_pass=np.array([r.passed for r in reports]),
        body_pass=np.array(body_ok),
    )


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rho; NaN when either side is constant or has fewer than three values."""
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    return float(spearmanr(x, y).statistic)


def matthews(a: np.ndarray, b: np.ndarray) -> float:
    """Matthews correlation of two boolean verdicts; NaN when either is constant."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    tp, tn = float(np.sum(a & b)), float(np.sum(~a & ~b))
    fp, fn = float(np.sum(~a & b)), float(np.sum(a & ~b))
    denom = math.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    return (tp * tn - fp * fn) / denom if denom > 0 else math.nan


def proxy_estimates(pairs: Sequence[CandidatePairs], seed: int) -> dict[str, Estimate]:
    """The three correlations with their bootstrap intervals over phrases."""
    spread = [p for p in pairs if np.ptp(p.body_bas) >= MIN_BAS_SPREAD]
    bas = np.array([rank_correlation(p.musicality, p.body_bas) for p in spread])
    shake = np.array([rank_correlation(p.jerk, p.body_jitter) for p in pairs])

    def mcc(idx: np.ndarray) -> float:
        chosen = [pairs[i] for i in idx]
        return matthews(
            np.concatenate([p.sanity_pass for p in chosen]),
            np.concatenate([p.body_pass for p in chosen]),
        )

    verdict = bootstrap_statistic(mcc, len(pairs), seed)
    return {
        "musicality_vs_body_bas": bootstrap_mean(bas, seed),
        "jerk_vs_body_jitter": bootstrap_mean(shake, seed),
        "sanity_vs_body": verdict,
    }


def proxy_record(
    decoder: BodyDecoder,
    scorer: MusicalityScorer,
    checker: SanityChecker,
    bounds: dict[str, float],
    phrases: Sequence[EvalPhrase],
    draws: Sequence[Drawn],
    candidates: int,
    seed: int,
) -> ProxyRecord:
    """``proxy_validation`` of a set: the estimates, the bounds and the scatter points."""
    pairs = [
        phrase_pairs(
            decoder, scorer, checker, bounds, p, d.motions[:candidates], d.reports[:candidates]
        )
        for p, d in zip(phrases, draws, strict=True)
    ]
    estimates = proxy_estimates(pairs, seed)
    return ProxyRecord(
        estimates={k: Metric.of(v) for k, v in estimates.items()},
        candidates=candidates,
        body_bounds={k: round(v, 4) for k, v in bounds.items()},
        points=tuple(
            ProxyPoints(
                musicality=_stored(p.musicality.round(4)),
                body_bas=_stored(p.body_bas.round(4)),
                jerk=_stored(p.jerk.round(2)),
                body_jitter=_stored(p.body_jitter.round(3)),
                sanity_pass=tuple(bool(v) for v in p.sanity_pass),
                body_pass=tuple(bool(v) for v in p.body_pass),
            )
            for p in pairs
        ),
    )


def _stored(values: np.ndarray) -> tuple[float | None, ...]:
    """Values as evaluation.json stores them (a non-finite one as None)."""
    return tuple(float(v) if np.isfinite(v) else None for v in values.tolist())
