"""Grid cells and ablations: how one phrase's drawn candidates become the returned motion.

A :class:`Cell` is (candidates, steps, guidance, ablation). Every cell selects from the first
``candidates`` of the phrase's draws at (steps, guidance) (evaluation/draws.py); the ablations
that need no retraining change only the selection:

* ``None``: the system as shipped: ``SpeculativeSampler.select`` (checks, ranking, refinement);
* ``no-ranking``: a random passing candidate (a random candidate when none passes), seeded per
  phrase, then refined as usual but alone (``refine.attempts = 1``: choosing the most musical
  of several rescued candidates would be ranking again): what the musicality ranking adds;
* ``no-sanity``: every candidate scored, the highest-scoring one returned as drawn, checks and
  refinement ignored: what the checks add (``selected_pass_rate`` says how often that motion
  would have passed);
* ``thresholds-x0.75`` / ``thresholds-x1.5``: every sanity threshold scaled (not the settings
  that define a measurement: ``jerk_quantile``, ``phase_wrap_min``, ``coherence_floor``),
  checks and refinement with the scaled thresholds;
* ``no-refinement``: selection as shipped, refinement off;
* ``guidance-0``: the unconditional model (guidance 0) at the cell's candidates and steps.

Ablations that need a model trained without a part (no attention, no audio conditioner) are
whole evaluations of that model (``--model``), compared by ``--compare NAME=DIR``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cc_motiongen.checkpoint.exported import LoadedModel
from cc_motiongen.config import SanityConfig, Settings
from cc_motiongen.errors import ConfigError
from cc_motiongen.evaluation.sets import EvalPhrase
from cc_motiongen.inference.draw import Drawn
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.inference.select import rank_candidates
from cc_motiongen.types import Candidate, SanityReport

ABLATIONS = (
    "no-ranking",
    "no-sanity",
    "thresholds-x0.75",
    "thresholds-x1.5",
    "no-refinement",
    "guidance-0",
)
THRESHOLD_SCALES = {"thresholds-x0.75": 0.75, "thresholds-x1.5": 1.5}
NOT_THRESHOLDS = frozenset({"jerk_quantile", "phase_wrap_min", "coherence_floor"})


@dataclass(frozen=True)
class Cell:
    candidates: int
    steps: int
    guidance: float
    ablation: str | None = None

    @property
    def draw_key(self) -> tuple[int, float]:
        """The draws this cell selects from: (steps, guidance)."""
        return (self.steps, 0.0 if self.ablation == "guidance-0" else self.guidance)

    def label(self) -> str:
        base = f"N={self.candidates} steps={self.steps} g={self.guidance:g}"
        return base if self.ablation is None else f"{base} [{self.ablation}]"


@dataclass(frozen=True)
class Outcome:
    """What one cell returned for one phrase."""

    motion: np.ndarray  # (frames, 25) the returned motion
    passed: bool  # the returned motion passes the cell's checks
    refined: bool  # refinement changed it
    raw: tuple[SanityReport, ...]  # the cell's checks of its candidates as drawn
    seconds: float  # drawing + checking + selection + refinement of this phrase


def scaled_sanity(sanity: SanityConfig, factor: float) -> SanityConfig:
    """Every threshold of ``sanity`` times ``factor`` (measurement settings kept)."""
    fields = sanity.model_dump()
    scaled = {
        k: v * factor
        for k, v in fields.items()
        if isinstance(v, float) and not isinstance(v, bool) and k not in NOT_THRESHOLDS
    }
    return sanity.model_copy(update=scaled)


class Selectors:
    """One sampler per selection variant, sharing the loaded model (nothing is copied)."""

    def __init__(self, loaded: LoadedModel, settings: Settings) -> None:
        self.settings = settings
        self.shipped = SpeculativeSampler.from_model(loaded, settings)
        self.plain = self._variant(loaded, refine={"enabled": False})
        self.unranked = self._variant(loaded, refine={"attempts": 1})
        self.scaled = {
            name: SpeculativeSampler.from_model(
                loaded,
                settings.model_copy(update={"sanity": scaled_sanity(settings.sanity, factor)}),
            )
            for name, factor in THRESHOLD_SCALES.items()
        }
        for sampler in (self.shipped, self.plain, self.unranked, *self.scaled.values()):
            sampler.assessor.memo = {}  # a candidate is refined once per condition

    def _variant(self, loaded: LoadedModel, **sections: dict[str, object]) -> SpeculativeSampler:
        """A sampler whose settings differ from the shipped ones in the given section fields."""
        update = {
            name: getattr(self.settings, name).model_copy(update=fields)
            for name, fields in sections.items()
        }
        return SpeculativeSampler.from_model(loaded, self.settings.model_copy(update=update))

    def outcome(self, cell: Cell, draws: Drawn, phrase: EvalPhrase, seed: int) -> Outcome:
        """The motion ``cell`` returns for ``phrase`` from its ``draws``."""
        n = cell.candidates
        if n > draws.motions.shape[0]:
            raise ConfigError("a cell asks for more candidates than were drawn", found=n)
        motions, seeds, reports = draws.motions[:n], draws.seeds[:n], draws.reports[:n]
        if cell.ablation == "no-sanity":
            return self._by_score(motions, reports, phrase, draws.seconds_for(n))
        sampler = self._sampler(cell.ablation)
        if sampler is not self.shipped:
            reports = sampler.assessor.check(motions, phrase.condition)
        order = _random_first(seed) if cell.ablation == "no-ranking" else rank_candidates
        result = sampler.select(motions, list(seeds), list(reports), phrase.condition, order=order)
        # The selection's own clock: memoised refinements count what they cost when they ran.
        # (A variant's re-check costs what the draw's check did, already in seconds_for.)
        m = result.metrics
        return Outcome(
            result.best.motion,
            result.best.sanity.passed,
            result.refined,
            tuple(reports),
            draws.seconds_for(n) + m.validation_time_s + m.refinement_time_s,
        )

    def _sampler(self, ablation: str | None) -> SpeculativeSampler:
        if ablation in THRESHOLD_SCALES:
            return self.scaled[ablation]
        variants = {"no-refinement": self.plain, "no-ranking": self.unranked}
        return variants.get(ablation or "", self.shipped)

    def _by_score(
        self,
        motions: np.ndarray,
        reports: list[SanityReport],
        phrase: EvalPhrase,
        drawn_s: float,
    ) -> Outcome:
        """``no-sanity``: the highest musicality of all candidates, returned as drawn."""
        scorer, fps = self.shipped.assessor.scorer, self.shipped.fps
        finite = [i for i in range(len(motions)) if np.isfinite(motions[i]).all()]
        pool = finite or list(range(len(motions)))
        tick = time.perf_counter()
        scores = scorer.score_batch(motions[pool], fps, phrase.condition) if finite else []
        best = pool[int(np.argmax([s.total for s in scores]))] if finite else 0
        seconds = drawn_s + time.perf_counter() - tick
        return Outcome(motions[best], reports[best].passed, False, tuple(reports), seconds)


def _random_first(seed: int) -> Callable[[list[Candidate]], list[Candidate]]:
    """A ranking that puts a random passing candidate first (a random one when none passes);
    the rest keep the shipped order (refinement attempts follow it when none passes)."""

    def order(candidates: list[Candidate]) -> list[Candidate]:
        rng = np.random.default_rng(seed)
        passing = [c for c in candidates if c.sanity.passed] or list(candidates)
        chosen = passing[int(rng.integers(len(passing)))]
        return [chosen, *(c for c in rank_candidates(candidates) if c is not chosen)]

    return order
