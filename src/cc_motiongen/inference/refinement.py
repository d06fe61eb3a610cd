"""Refinement at selection time: which ranked candidates are refined, and which is returned.

:class:`RankedRefinement` is step 4's refinement of :class:`~cc_motiongen.inference.sampler.
SpeculativeSampler`. A passing top candidate is returned as drawn (``refine.when =
"failing"``, the default: the exception, not the rule) or refined (``"always"``). When none
passed: the first ``refine.attempts`` of the ranking, returning the most musical one that
refinement makes pass (else the top candidate's outcome): without raw passes the ranking cannot
use musicality, refinement plus scoring can. An accepted refinement gets its Beat Alignment
Score again.

``memo``: ``cc-motiongen evaluate`` selects from the same draws many ways; with a dict here a
candidate is refined once per condition object and its recorded outcome (time included) is
returned on the next call. None (the default): every call refines.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np

from cc_motiongen.config import RefineConfig
from cc_motiongen.inference.refine import ProximalRefiner, RefinementOutcome, refine_candidate
from cc_motiongen.types import AudioCondition, Candidate
from cc_motiongen.validation.beats import beat_alignment_batch
from cc_motiongen.validation.musicality import MusicalityScorer
from cc_motiongen.validation.sanity import SanityChecker

MemoKey = tuple[bytes, int, int]  # motion digest, candidate index, id of the condition


class RankedRefinement:
    """Refines ranked candidates with a refiner, the checks and the scorer of one sampler."""

    def __init__(
        self,
        refiner: ProximalRefiner,
        checker: SanityChecker,
        scorer: MusicalityScorer,
        *,
        fps: float,
        config: RefineConfig,
        scale: np.ndarray,
        bas_sigma: float,
    ) -> None:
        self.refiner, self.checker, self.scorer = refiner, checker, scorer
        self.fps, self.config, self.scale, self.bas_sigma = fps, config, scale, bas_sigma
        self.memo: dict[MemoKey, RefinementOutcome] | None = None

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
        """Refine one candidate (through :attr:`memo` when it is set)."""
        if self.memo is None:
            return self._refine(candidate, condition)
        digest = hashlib.blake2b(candidate.motion.tobytes(), digest_size=16).digest()
        key = (digest, candidate.index, id(condition))
        if key not in self.memo:
            self.memo[key] = self._refine(candidate, condition)
        return self.memo[key]

    def _refine(self, candidate: Candidate, condition: AudioCondition) -> RefinementOutcome:
        outcome = refine_candidate(
            candidate,
            self.refiner,
            self.checker,
            self.scorer,
            condition,
            self.fps,
            self.config.score_margin,
            scale=self.scale,
        )
        if not outcome.record.accepted:
            return outcome
        bas = beat_alignment_batch(
            outcome.candidate.motion[None], self.fps, condition, self.bas_sigma
        )
        return replace(outcome, candidate=replace(outcome.candidate, beat_alignment=bas[0]))
