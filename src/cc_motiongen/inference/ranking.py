"""Ranking and verdict of a phrase's candidates.

Passed before failed; passed by musicality score (high first); failed least-bad first
(:func:`badness`); ties by index, so the order is total and repeatable. :func:`verdict` says in
one line what passed as drawn and what refinement did.
"""

from __future__ import annotations

import numpy as np

from cc_motiongen.inference.refine import RefinementOutcome
from cc_motiongen.results import Verdict
from cc_motiongen.types import Candidate, SanityReport


def badness(report: SanityReport) -> tuple[float, float, float]:
    """Sort key of a failed candidate: non-finite worst, then fewer failed checks, then the
    summed excess ``value / threshold`` of the failed ones."""
    failed = [c for c in report.checks if c.passed is False]
    if any(c.name == "finite" for c in failed):
        return (1.0, float(len(failed)), float("inf"))
    excess = sum((c.value or 0.0) / max(c.threshold or 0.0, 1e-12) for c in failed)
    return (0.0, float(len(failed)), excess if np.isfinite(excess) else float("inf"))


def rank_candidates(candidates: list[Candidate] | tuple[Candidate, ...]) -> list[Candidate]:
    """Passed before failed; passed by score (high first), failed least-bad first; ties by
    index, so the order is total and repeatable."""

    def key(c: Candidate) -> tuple[int, float, tuple[float, float, float], int]:
        if c.sanity.passed:
            return (0, -(c.score.total if c.score is not None else 0.0), (0.0, 0.0, 0.0), c.index)
        return (1, 0.0, badness(c.sanity), c.index)

    return sorted(candidates, key=key)


def verdict(
    candidates: list[Candidate], best: Candidate, outcome: RefinementOutcome | None
) -> Verdict:
    """A plain one-line verdict of one phrase: what passed as drawn, what refinement did."""
    n = len(candidates)
    passed = sum(c.sanity.passed for c in candidates)
    refined = outcome is not None and outcome.record.accepted
    if passed:
        score = best.score.total if best.score is not None else 0.0
        note = " (refined)" if refined else ""
        return Verdict(
            "ok",
            f"candidate {best.index} (seed {best.seed}) selected{note}: {passed} of {n} "
            f"passed the sanity checks; score {score:.3f}",
        )
    if refined and best.sanity.passed:
        return Verdict(
            "rescued_by_refinement",
            f"none of the {n} candidates passed the sanity checks; refinement made the least-bad "
            f"one (candidate {best.index}, seed {best.seed}) pass",
        )
    return Verdict(
        "no_candidate_passed",
        f"none of the {n} candidates passed the sanity checks; returning the least-bad one "
        f"(candidate {best.index}, seed {best.seed}), marked failed: {best.sanity.summary()}",
    )
