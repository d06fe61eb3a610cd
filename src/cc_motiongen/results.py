"""The record of a generation, a small typed record: metrics, verdict, refinement,
and for a song its phrases.

:class:`GenerationResult` is what ``SpeculativeSampler.generate`` returns for one phrase and
``generate_song`` for a whole song; ``output/folder.py`` writes it as ``result.json`` and the
report draws from that file. Every field is typed: nothing travels as a string-keyed dict.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal, NamedTuple, get_args

from cc_motiongen.types import Candidate

Status = Literal[
    "ok", "no_candidate_passed", "rescued_by_refinement", "song_failed_sanity", "no_steady_beat"
]
STATUSES: tuple[Status, ...] = get_args(Status)


class Verdict(NamedTuple):
    """A plain one-line verdict: a status key of :data:`STATUSES` and its message."""

    status: Status
    message: str


@dataclass(frozen=True)
class RefinementRecord:
    """What proximal refinement did to one motion and whether it was kept. Timings are in
    :class:`GenerationMetrics` only, so a record repeats bit for bit."""

    accepted: bool
    reason: str
    passed_before: bool
    passed_after: bool
    score_before: float | None
    score_after: float | None
    max_change: dict[str, float]  # per MotionDim group, physical units
    violations_before: dict[str, float] = field(default_factory=dict)
    violations_after: dict[str, float] = field(default_factory=dict)


def passed_count(pass_rate: float, drawn: int) -> int:
    """How many of ``drawn`` candidates passed, from their pass rate (what result.json keeps)."""
    return round(pass_rate * drawn)


@dataclass(frozen=True)
class GenerationMetrics:
    """The numbers of a generation (``result.json["metrics"]``, always numbers).

    ``sanity_pass_rate`` is over every candidate drawn, before refinement; ``refined_fraction``
    is the share of phrases whose returned motion was refined (one phrase: 1.0 or 0.0).
    """

    num_samples: int
    sanity_pass_rate: float
    selected_passed: bool
    diffusion_time_s: float
    validation_time_s: float
    refinement_time_s: float
    total_time_s: float
    best_score: float
    mean_score: float
    refined_fraction: float

    @property
    def raw_passed(self) -> int:
        """Candidates that passed the sanity checks as drawn (before refinement)."""
        return passed_count(self.sanity_pass_rate, self.num_samples)


@dataclass(frozen=True)
class BodyBeat:
    """Is the decoded body on the beat? The Beat Alignment Score of its kinematic beats (the
    minima of its mean joint speed, SMPL-24 joints) against the music's beats, with the chance
    level of the same beats shifted at random (``validation.body_beats``)."""

    music_to_motion: float  # Bailando's direction: over the music's beats
    motion_to_music: float  # AIST++'s BeatAlign: over the kinematic beats
    chance: float  # the random-shift level of music_to_motion
    beats_per_s: float  # kinematic beats per second
    sigma_s: float


@dataclass(frozen=True)
class SongPhrase:
    """One generated phrase of a song: where it sits, its own generation, and whether the
    song's returned motion over its frames was refined (by its own refinement or the song's)."""

    index: int
    kind: str
    start_frame: int
    end_frame: int
    start_time: float
    end_time: float
    result: GenerationResult
    refined: bool


@dataclass(frozen=True)
class GenerationResult:
    """The returned motion (``best``), the ranking, metrics and verdict of one generation.

    ``refinement``: for one phrase the refinement of the selected candidate, for a song that of
    the stitched motion (None when not attempted). ``phrases``: a song's phrases in order, empty
    for one phrase.
    """

    best: Candidate
    candidates: tuple[Candidate, ...]
    metrics: GenerationMetrics
    fps: float
    verdict: Verdict
    refinement: RefinementRecord | None = None
    phrases: tuple[SongPhrase, ...] = ()
    beat: BeatConfidence | None = None  # of the audio file analysed; None for stored phrases
    schedule: str | None = None  # a song's phrase schedule that ran (two_pass, in_order)
    body_beat: BodyBeat | None = None  # of the decoded returned motion; None when not decoded

    @property
    def refined(self) -> bool:
        """Whether the returned motion (any part of it, for a song) was refined."""
        return self.metrics.refined_fraction > 0


# What leans on the beat: the phase-rate check, the beat-alignment and phrase-landing components
# and both Beat Alignment Score directions (validation/).
BEAT_DEPENDENT: tuple[str, ...] = (
    "phase_rate",
    "beat_alignment",
    "phrase_landing",
    "music_to_motion",
    "motion_to_music",
)


@dataclass(frozen=True)
class BeatConfidence:
    """How periodic the onsets of the input were (data/tempo.py, step 7) against the level
    ``audio.min_beat_confidence`` below which no steady beat was found."""

    confidence: float
    level: float

    @property
    def steady(self) -> bool:
        return self.confidence >= self.level

    @property
    def unreliable(self) -> tuple[str, ...]:
        """The checks and scores that mean little without a steady beat (empty with one)."""
        return () if self.steady else BEAT_DEPENDENT


def with_beat_confidence(
    result: GenerationResult, confidence: float, level: float
) -> GenerationResult:
    """``result`` with its beat confidence; below ``level`` the verdict says that no steady beat
    was found (status ``no_steady_beat`` unless the motion failed: that status stays), and the
    motion is still returned."""
    beat = BeatConfidence(float(confidence), float(level))
    verdict = result.verdict
    if not beat.steady:
        message = (
            f"no steady beat found (beat confidence {beat.confidence:.3f} < {beat.level:.3f}): "
            f"phase- and beat-dependent scores are unreliable; {verdict.message}"
        )
        failed = verdict.status in ("no_candidate_passed", "song_failed_sanity")
        verdict = Verdict(verdict.status if failed else "no_steady_beat", message)
    return replace(result, beat=beat, verdict=verdict)
