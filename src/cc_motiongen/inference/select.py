"""The assessor: drawn motion -> checked, scored, ranked candidates, and the refinement policy.

:class:`Assessor` is the one place motion becomes a :class:`~cc_motiongen.types.Candidate`:
every motion is sanity-checked (:meth:`Assessor.check`), the passing ones are scored for
musicality and every one gets the Beat Alignment Score both ways (:meth:`Assessor.candidates`).
A phrase's candidates, a stitched song, an edited song and a refined motion are all assessed
here.

Ranking (:func:`rank_candidates`): passed before failed; passed by musicality score (high
first); failed least-bad first (:func:`badness`); ties by index, so the order is total and
repeatable. :func:`verdict` says in one line what passed as drawn and what refinement did.

Refinement (:meth:`Assessor.refine_ranked`): a passing top candidate is returned as drawn
(``refine.when = "failing"``, the default: the exception, not the rule) or refined
(``"always"``). When none passed: the first ``refine.attempts`` of the ranking, returning the
most musical one that refinement makes pass (else the top candidate's outcome): without raw
passes the ranking cannot use musicality, refinement plus scoring can. One refinement
(:meth:`Assessor.refine`) runs the proximal refiner (``inference/proximal.py``), assesses the
refined motion again, and keeps it only if it passes and its musicality does not fall by more
than ``refine.score_margin`` (:func:`decide`).

``memo``: ``cc-motiongen evaluate`` selects from the same draws many ways; with a dict here a
candidate is refined once per condition object and its recorded outcome (time included) is
returned on the next call. None (the default): every call refines.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass

import numpy as np

from cc_motiongen.config import RefineConfig
from cc_motiongen.inference.proximal import ProximalRefiner
from cc_motiongen.results import RefinementRecord, Verdict
from cc_motiongen.types import AudioCondition, Candidate, MotionDim, MusicalityScore, SanityReport
from cc_motiongen.validation.beats import beat_alignment_batch
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

MemoKey = tuple[bytes, int, int]  # motion digest, candidate index, id of the condition


@dataclass(frozen=True)
class RefinementOutcome:
    """The candidate refinement returns (the refined one if kept, else the original), the
    record of what it did, and how long it took."""

    candidate: Candidate
    record: RefinementRecord
    time_s: float = 0.0


class Assessor:
    """Checks, scores, ranks and refines the candidates of one sampler (module docstring)."""

    def __init__(
        self,
        checker: SanityChecker,
        scorer: MusicalityScorer,
        refiner: ProximalRefiner,
        *,
        fps: float,
        config: RefineConfig,
        bas_sigma: float,
        scale: np.ndarray | None = None,
    ) -> None:
        self.checker, self.scorer, self.refiner = checker, scorer, refiner
        self.fps, self.config, self.bas_sigma = fps, config, bas_sigma
        self.scale = scale  # (25,) the refinement's metric (the data's std); None: the sample's
        self.memo: dict[MemoKey, RefinementOutcome] | None = None

    def check(self, motions: np.ndarray, condition: AudioCondition) -> list[SanityReport]:
        """The sanity report of each of ``motions (n, F, 25)`` at ``condition``'s tempo."""
        return self.checker.check_batch(motions, self.fps, condition.tempo)

    def candidates(
        self,
        motions: np.ndarray,
        seeds: list[int],
        condition: AudioCondition,
        reports: list[SanityReport] | None = None,
        indices: list[int] | None = None,
    ) -> list[Candidate]:
        """``motions (n, F, 25)`` as candidates: checked (unless their ``reports`` are given),
        the passing ones scored, every one with its Beat Alignment Score; candidate ``i`` has
        index ``indices[i]`` (default ``i``) and seed ``seeds[i]``."""
        reports = self.check(motions, condition) if reports is None else reports
        passing = [i for i, r in enumerate(reports) if r.passed]
        scores: dict[int, MusicalityScore] = {}
        if passing:
            batch = self.scorer.score_batch(motions[passing], self.fps, condition)
            scores = dict(zip(passing, batch, strict=True))
        bas = beat_alignment_batch(motions, self.fps, condition, self.bas_sigma)
        indices = list(range(len(seeds))) if indices is None else indices
        return [
            Candidate(indices[i], seeds[i], motions[i], reports[i], scores.get(i), bas[i])
            for i in range(len(seeds))
        ]

    def refine_ranked(
        self, ranked: list[Candidate], condition: AudioCondition, timer: dict[str, float]
    ) -> tuple[Candidate, RefinementOutcome | None]:
        """The returned candidate and its refinement outcome (None: a passing top candidate
        under ``refine.when = "failing"``, returned as drawn); time added to
        ``timer["refinement"]``."""
        if ranked[0].sanity.passed:
            if self.config.when == "failing":
                return ranked[0], None
            outcome = self.refine(ranked[0], condition)
            timer["refinement"] += outcome.time_s
            return outcome.candidate, outcome
        outcomes = []
        for candidate in ranked[: self.config.attempts]:
            outcomes.append(self.refine(candidate, condition))
            timer["refinement"] += outcomes[-1].time_s
        rescued = [o for o in outcomes if o.record.accepted and o.candidate.sanity.passed]
        if not rescued:
            return outcomes[0].candidate, outcomes[0]
        best = max(rescued, key=lambda o: o.candidate.score.total if o.candidate.score else 0.0)
        return best.candidate, best

    def refine(self, candidate: Candidate, condition: AudioCondition) -> RefinementOutcome:
        """Refine one candidate, assess it again, keep it only if :func:`decide` agrees
        (through :attr:`memo` when it is set)."""
        if self.memo is None:
            return self._refine(candidate, condition)
        digest = hashlib.blake2b(candidate.motion.tobytes(), digest_size=16).digest()
        key = (digest, candidate.index, id(condition))
        if key not in self.memo:
            self.memo[key] = self._refine(candidate, condition)
        return self.memo[key]

    def _refine(self, candidate: Candidate, condition: AudioCondition) -> RefinementOutcome:
        start = time.perf_counter()
        motion = self.refiner.refine(candidate.motion, self.fps, self.scale, condition.tempo)
        refined = self.candidates(
            motion[None], [candidate.seed], condition, None, [candidate.index]
        )[0]
        before = candidate.score.total if candidate.score is not None else None
        after = refined.score.total if refined.score is not None else None
        passed = refined.sanity.passed
        accepted, reason = decide(
            candidate.sanity.passed, before, passed, after, self.config.score_margin
        )
        record = RefinementRecord(
            accepted=accepted,
            reason=reason,
            passed_before=candidate.sanity.passed,
            passed_after=passed,
            score_before=before,
            score_after=after,
            max_change=max_change(candidate.motion, motion),
            violations_before=self.refiner.violation_values(candidate.motion, self.fps),
            violations_after=self.refiner.violation_values(motion, self.fps),
        )
        chosen = refined if accepted else candidate
        return RefinementOutcome(chosen, record, time.perf_counter() - start)


def max_change(before: np.ndarray, after: np.ndarray) -> dict[str, float]:
    """Largest absolute change of each MotionDim group between two ``(F, 25)`` motions."""
    diff = np.abs(np.asarray(after, np.float64) - np.asarray(before, np.float64))
    return {name: float(diff[:, sl].max()) for name, sl in MotionDim.GROUPS.items()}


def decide(
    passed_before: bool,
    score_before: float | None,
    passed_after: bool,
    score_after: float | None,
    margin: float,
) -> tuple[bool, str]:
    """Keep the refinement only if it passes and its score falls by at most ``margin``."""
    if not passed_after:
        return False, "refined motion fails the sanity checks"
    if not passed_before or score_before is None:
        return True, "refinement turned a failing candidate into a passing one"
    drop = score_before - (score_after or 0.0)
    if drop > margin:
        return False, f"refinement lowers the score by {drop:.4g} > margin {margin:.4g}"
    return True, f"refined motion passes; score change {-drop:+.4g} (margin {margin:.4g})"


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
