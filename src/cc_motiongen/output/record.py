"""result.json as typed records: :class:`ResultFile`, written by :meth:`ResultFile.to_json` and read
back, strictly, by :func:`read_result`.

The record is built from a generation (:func:`result_file`: the :class:`GenerationResult`, its
condition and the caller's facts, :class:`GenerationInfo`) and holds the sub-records the
generation itself is made of (``results.GenerationMetrics``, ``RefinementRecord``, ``BodyBeat``,
``BeatConfidence``; ``types.CheckResult``, ``MusicalityScore``, ``BeatAlignment``), so the file
has one schema, stated here once. Reading a written record gives the same record, and writing a
read record gives the same bytes (:func:`result_bytes`).

Reading is strict: a missing or ill-typed key is a :class:`~cc_motiongen.errors.DataError`
naming the file, the key's whole path, what was expected and what was found. Two exceptions,
both deliberate:

* keys added to schema 1 after its first folders were written may be absent and read as their
  neutral value (:data:`ADDED_LATER`): ``beat`` and ``body_beat`` (None), a phrase's ``refined``
  (False) and ``body_beat`` (None), ``details.song_schedule`` and ``input.audio_sha256`` (None);
* top-level keys this version does not know (a newer writer's) are not read; their names are
  kept in :attr:`ResultFile.ignored`, and they are not written back.

A strict-JSON ``null`` where a number must be is NaN (what the writer stored for it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TypeVar

import numpy as np

from cc_motiongen import manifest
from cc_motiongen.errors import DataError
from cc_motiongen.output.fields import Fields, ScalarMap
from cc_motiongen.results import (
    STATUSES,
    BeatConfidence,
    BodyBeat,
    GenerationMetrics,
    GenerationResult,
    RefinementRecord,
    SongPhrase,
    Verdict,
)
from cc_motiongen.types import (
    AudioCondition,
    BeatAlignment,
    Candidate,
    CheckResult,
    MusicalityScore,
)

SCHEMA_VERSION = 1
METRIC_NAMES: tuple[str, ...] = tuple(f.name for f in fields(GenerationMetrics))
# keys of schema 1 that folders written before they were added lack (module docstring)
ADDED_LATER = (
    "beat",
    "body_beat",
    "phrases[].refined",
    "phrases[].body_beat",
    "details.song_schedule",
    "input.audio_sha256",
)
Json = dict[str, object]
T = TypeVar("T")


# ---------------------------------------------------------------- the records


@dataclass(frozen=True)
class InputRecord:
    """result.json's ``input``: the file a generation was drawn from (a stored phrase's
    ``features`` or a song's ``audio``, as given) and the song's SHA-256 (None without one)."""

    features: str | None = None
    audio: str | None = None
    audio_sha256: str | None = None

    def to_json(self) -> dict[str, str | None]:
        """The record as result.json holds it (this key order)."""
        return {"features": self.features, "audio": self.audio, "audio_sha256": self.audio_sha256}

    @classmethod
    def read(cls, doc: Fields) -> InputRecord:
        sha = doc.optional_text("audio_sha256") if doc.has("audio_sha256") else None
        return cls(doc.optional_text("features"), doc.optional_text("audio"), sha)


@dataclass(frozen=True)
class ModelRecord:
    """The model a generation was drawn with: its folder and training step."""

    path: str
    step: int | None


@dataclass(frozen=True)
class SeamJump:
    """The continuity at one seam of an edit: the jump of velocity and acceleration between
    frames ``frame - 1`` and ``frame`` (norm) and each as a ratio to the song's median
    frame-to-frame change (1: an ordinary frame)."""

    frame: float
    velocity: float
    velocity_ratio: float
    acceleration: float
    acceleration_ratio: float


@dataclass(frozen=True)
class EditRecord:
    """result.json's ``edit``: the earlier song, the stretch (seconds, frames ``[f0, f1)``) and
    the window drawn, the channels held, the root path file, the candidate kept, the seams."""

    source: str
    from_s: float
    to_s: float
    frames: tuple[int, ...]
    window: tuple[int, ...]
    keep_channels: tuple[str, ...]
    held_channels: tuple[int, ...]
    path: str | None
    selected_candidate: int
    seams: tuple[SeamJump, ...]


@dataclass(frozen=True)
class GenerationInfo:
    """The caller's facts in result.json: the input, the model, the sampling settings that ran
    and the recorded settings sections as stored (flat scalar mappings: ``config`` reads them),
    and an edit's record. Absent ones (None) are not written."""

    input: InputRecord = InputRecord()
    model: ModelRecord | None = None
    sampling: ScalarMap | None = None
    refine: ScalarMap | None = None
    sanity: ScalarMap | None = None
    musicality: ScalarMap | None = None
    edit: EditRecord | None = None


@dataclass(frozen=True)
class SelectedRecord:
    """The returned motion's candidate: its index and seed, whether it passes and was refined."""

    index: int
    seed: int
    passed: bool
    refined: bool


@dataclass(frozen=True)
class SongDetails:
    """A song's stitched score and the phrase schedule that ran (``details``; {} for a phrase)."""

    song_score: float | None
    song_schedule: str | None


@dataclass(frozen=True)
class ConditionRecord:
    """The condition generated for: audio frame rate, duration, tempo, beats and bars."""

    audio_fps: float
    duration_s: float
    tempo: float | None
    num_beats: int
    num_bars: int


@dataclass(frozen=True)
class PhraseRecord:
    """One phrase of a song: its span, what it drew, what passed before refinement, whether the
    returned motion over its frames was refined, its own refinement, metrics and body beat."""

    index: int
    kind: str
    start_time: float
    end_time: float
    start_frame: int
    end_frame: int
    selected_seed: int
    selected_passed: bool
    drawn: int
    raw_passed: int
    raw_pass_rate: float
    refined: bool
    refinement: RefinementRecord | None
    metrics: GenerationMetrics
    body_beat: BodyBeat | None


@dataclass(frozen=True)
class CandidateRecord:
    """One candidate: rank, index, seed, every check, score components, BAS both ways."""

    rank: int
    index: int
    seed: int
    passed: bool
    failed_checks: tuple[str, ...]
    checks: tuple[CheckResult, ...]
    score: MusicalityScore | None
    beat_alignment: BeatAlignment | None


@dataclass(frozen=True)
class FileRecord:
    """A file's size and SHA-256 (the manifest's entry)."""

    bytes: int
    sha256: str


@dataclass(frozen=True)
class CatalogueRecord:
    """A catalogue song's ``catalogue``: the song, its source and every other file of the
    folder (written last by ``commands.catalogue_store``)."""

    song: str
    source: str
    files: dict[str, FileRecord]


@dataclass(frozen=True)
class ResultFile:
    """The whole of result.json (module docstring). ``phrases`` is empty for one phrase;
    ``details`` None for one phrase (written as ``{}``)."""

    verdict: Verdict
    fps: float
    frames: int
    selected: SelectedRecord
    metrics: GenerationMetrics
    refinement: RefinementRecord | None
    details: SongDetails | None
    beat: BeatConfidence | None
    body_beat: BodyBeat | None
    condition: ConditionRecord
    info: GenerationInfo
    phrases: tuple[PhraseRecord, ...]
    candidates: tuple[CandidateRecord, ...]
    catalogue: CatalogueRecord | None = None
    ignored: tuple[str, ...] = ()  # unknown top-level keys found when read (not written back)
    schema_version: int = SCHEMA_VERSION

    @property
    def input(self) -> InputRecord:
        return self.info.input

    @property
    def raw_passed(self) -> int:
        """Candidates that passed the sanity checks as drawn (before refinement)."""
        return self.metrics.raw_passed

    def to_json(self) -> Json:
        """The document result.json holds, in its key order."""
        info = self.info
        doc: Json = {
            "schema_version": self.schema_version,
            "status": self.verdict.status,
            "message": self.verdict.message,
            "fps": self.fps,
            "frames": self.frames,
            "selected": asdict(self.selected),
            "metrics": asdict(self.metrics),
            "refinement": _optional(self.refinement),
            "details": {} if self.details is None else asdict(self.details),
            "beat": None if self.beat is None else _beat_json(self.beat),
            "body_beat": _optional(self.body_beat),
            "condition": asdict(self.condition),
            "input": info.input.to_json(),
        }
        for name in ("model", "sampling", "refine", "sanity", "musicality", "edit"):
            value = getattr(info, name)
            if value is not None:
                doc[name] = dict(value) if isinstance(value, Mapping) else asdict(value)
        if self.phrases:
            doc["phrases"] = [asdict(p) for p in self.phrases]
        doc["candidates"] = [asdict(c) for c in self.candidates]
        if self.catalogue is not None:
            doc["catalogue"] = asdict(self.catalogue)
        return doc


def _optional(record: object) -> object:
    return None if record is None else asdict(record)  # type: ignore[call-overload]


def _beat_json(beat: BeatConfidence) -> Json:
    return {
        "confidence": beat.confidence,
        "level": beat.level,
        "steady": beat.steady,
        "unreliable": list(beat.unreliable),
    }


# ---------------------------------------------------------------- from a generation


def result_file(
    result: GenerationResult, condition: AudioCondition, info: GenerationInfo | None = None
) -> ResultFile:
    """The record of a generation: its result, the condition it was drawn for, the caller's
    facts (``info``; None: an input record naming no file and nothing else)."""
    best, song = result.best, bool(result.phrases)
    song_score = best.score.total if best.score is not None else None
    return ResultFile(
        verdict=result.verdict,
        fps=result.fps,
        frames=int(best.motion.shape[0]),
        selected=SelectedRecord(best.index, best.seed, best.sanity.passed, result.refined),
        metrics=result.metrics,
        refinement=result.refinement,
        details=SongDetails(song_score, result.schedule) if song else None,
        beat=result.beat,
        body_beat=result.body_beat,
        condition=ConditionRecord(
            audio_fps=condition.fps,
            duration_s=condition.duration,
            tempo=condition.tempo,
            num_beats=int(np.asarray(condition.beat_times).size),
            num_bars=int(np.asarray(condition.bar_times).size),
        ),
        info=info or GenerationInfo(),
        phrases=tuple(phrase_record(p) for p in result.phrases),
        candidates=tuple(candidate_record(r, c) for r, c in enumerate(result.candidates)),
    )


def phrase_record(phrase: SongPhrase) -> PhraseRecord:
    """One phrase of a song as result.json keeps it."""
    result, metrics = phrase.result, phrase.result.metrics
    return PhraseRecord(
        index=phrase.index,
        kind=phrase.kind,
        start_time=phrase.start_time,
        end_time=phrase.end_time,
        start_frame=phrase.start_frame,
        end_frame=phrase.end_frame,
        selected_seed=result.best.seed,
        selected_passed=result.best.sanity.passed,
        drawn=metrics.num_samples,
        raw_passed=metrics.raw_passed,
        raw_pass_rate=metrics.sanity_pass_rate,
        refined=phrase.refined,
        refinement=result.refinement,
        metrics=metrics,
        body_beat=result.body_beat,
    )


def candidate_record(rank: int, candidate: Candidate) -> CandidateRecord:
    """One candidate as result.json keeps it (its motion is in candidates.npz)."""
    return CandidateRecord(
        rank=rank,
        index=candidate.index,
        seed=candidate.seed,
        passed=candidate.sanity.passed,
        failed_checks=candidate.sanity.failed,
        checks=candidate.sanity.checks,
        score=candidate.score,
        beat_alignment=candidate.beat_alignment,
    )


# ---------------------------------------------------------------- reading it back

KNOWN_KEYS = (
    "schema_version",
    "status",
    "message",
    "fps",
    "frames",
    "selected",
    "metrics",
    "refinement",
    "details",
    "beat",
    "body_beat",
    "condition",
    "input",
    "model",
    "sampling",
    "refine",
    "sanity",
    "musicality",
    "edit",
    "phrases",
    "candidates",
    "catalogue",
)


def read_result(source: str | Path | bytes, file: str | Path = "result.json") -> ResultFile:
    """result.json read back as a :class:`ResultFile`, strictly (module docstring): ``source``
    is its path or its bytes (``file`` then names it in errors)."""
    if not isinstance(source, bytes):
        file, source = source, Path(source).read_bytes()
    doc = Fields(manifest.parse_json(source, file, DataError), file)
    version = doc.integer("schema_version")
    if version != SCHEMA_VERSION:
        raise doc.fail(
            "schema_version", str(SCHEMA_VERSION), str(version), "result.json of another schema"
        )
    status = doc.text("status")
    if status not in STATUSES:
        raise doc.fail("status", " | ".join(STATUSES), repr(status), "unknown status")
    phrases = doc.nodes("phrases") if doc.has("phrases") else []
    return ResultFile(
        verdict=Verdict(status, doc.text("message")),  # type: ignore[arg-type]
        fps=doc.positive("fps"),
        frames=doc.integer("frames"),
        selected=_selected(doc.node("selected")),
        metrics=read_metrics(doc.node("metrics")),
        refinement=_refinement(doc.optional_node("refinement")),
        details=_details(doc.node("details")),
        beat=_beat(doc.optional_node("beat")) if doc.has("beat") else None,
        body_beat=_body_beat(doc.optional_node("body_beat")) if doc.has("body_beat") else None,
        condition=_condition(doc.node("condition")),
        info=_info(doc),
        phrases=tuple(_phrase(p) for p in phrases),
        candidates=tuple(_candidate(c) for c in doc.nodes("candidates")),
        catalogue=_catalogue(doc.node("catalogue")) if doc.has("catalogue") else None,
        ignored=tuple(k for k in doc.names() if k not in KNOWN_KEYS),
        schema_version=version,
    )


def read_metrics(doc: Fields) -> GenerationMetrics:
    """``metrics``: exactly :data:`METRIC_NAMES`."""
    extra = [k for k in doc.names() if k not in METRIC_NAMES]
    if extra:
        raise doc.fail(extra[0], ", ".join(METRIC_NAMES), extra[0], "unknown metric")
    return GenerationMetrics(
        num_samples=doc.integer("num_samples"),
        sanity_pass_rate=doc.number("sanity_pass_rate"),
        selected_passed=doc.flag("selected_passed"),
        diffusion_time_s=doc.number("diffusion_time_s"),
        validation_time_s=doc.number("validation_time_s"),
        refinement_time_s=doc.number("refinement_time_s"),
        total_time_s=doc.number("total_time_s"),
        best_score=doc.number("best_score"),
        mean_score=doc.number("mean_score"),
        refined_fraction=doc.number("refined_fraction"),
    )


def _selected(doc: Fields) -> SelectedRecord:
    return SelectedRecord(
        doc.integer("index"), doc.integer("seed"), doc.flag("passed"), doc.flag("refined")
    )


def _refinement(doc: Fields | None) -> RefinementRecord | None:
    if doc is None:
        return None
    return RefinementRecord(
        accepted=doc.flag("accepted"),
        reason=doc.text("reason"),
        passed_before=doc.flag("passed_before"),
        passed_after=doc.flag("passed_after"),
        score_before=doc.optional_number("score_before"),
        score_after=doc.optional_number("score_after"),
        max_change=doc.number_map("max_change"),
        violations_before=doc.number_map("violations_before"),
        violations_after=doc.number_map("violations_after"),
    )


def _details(doc: Fields) -> SongDetails | None:
    if not doc.names():
        return None
    schedule = doc.optional_text("song_schedule") if doc.has("song_schedule") else None
    return SongDetails(doc.optional_number("song_score"), schedule)


def _beat(doc: Fields | None) -> BeatConfidence | None:
    if doc is None:
        return None
    doc.flag("steady"), doc.texts("unreliable")  # derived from the two, present in the file
    return BeatConfidence(doc.number("confidence"), doc.number("level"))


def _body_beat(doc: Fields | None) -> BodyBeat | None:
    return None if doc is None else _numbers(BodyBeat, doc)


def _condition(doc: Fields) -> ConditionRecord:
    return ConditionRecord(
        audio_fps=doc.number("audio_fps"),
        duration_s=doc.number("duration_s"),
        tempo=doc.optional_number("tempo"),
        num_beats=doc.integer("num_beats"),
        num_bars=doc.integer("num_bars"),
    )


def _info(doc: Fields) -> GenerationInfo:
    sections = {
        n: doc.scalar_map(n) if doc.has(n) else None
        for n in ("sampling", "refine", "sanity", "musicality")
    }
    model = doc.node("model") if doc.has("model") else None
    edit = doc.node("edit") if doc.has("edit") else None
    return GenerationInfo(
        input=InputRecord.read(doc.node("input")),
        model=None if model is None else _model(model),
        edit=None if edit is None else _edit(edit),
        **sections,
    )


def _model(doc: Fields) -> ModelRecord:
    return ModelRecord(doc.text("path"), doc.optional_integer("step"))


def _edit(doc: Fields) -> EditRecord:
    return EditRecord(
        source=doc.text("source"),
        from_s=doc.number("from_s"),
        to_s=doc.number("to_s"),
        frames=doc.integers("frames"),
        window=doc.integers("window"),
        keep_channels=doc.texts("keep_channels"),
        held_channels=doc.integers("held_channels"),
        path=doc.optional_text("path"),
        selected_candidate=doc.integer("selected_candidate"),
        seams=tuple(_numbers(SeamJump, s) for s in doc.nodes("seams")),
    )


def _phrase(doc: Fields) -> PhraseRecord:
    return PhraseRecord(
        index=doc.integer("index"),
        kind=doc.text("kind"),
        start_time=doc.number("start_time"),
        end_time=doc.number("end_time"),
        start_frame=doc.integer("start_frame"),
        end_frame=doc.integer("end_frame"),
        selected_seed=doc.integer("selected_seed"),
        selected_passed=doc.flag("selected_passed"),
        drawn=doc.integer("drawn"),
        raw_passed=doc.integer("raw_passed"),
        raw_pass_rate=doc.number("raw_pass_rate"),
        refined=doc.flag("refined") if doc.has("refined") else False,
        refinement=_refinement(doc.optional_node("refinement")),
        metrics=read_metrics(doc.node("metrics")),
        body_beat=_body_beat(doc.optional_node("body_beat")) if doc.has("body_beat") else None,
    )


def _candidate(doc: Fields) -> CandidateRecord:
    score = doc.optional_node("score")
    bas = doc.optional_node("beat_alignment")
    return CandidateRecord(
        rank=doc.integer("rank"),
        index=doc.integer("index"),
        seed=doc.integer("seed"),
        passed=doc.flag("passed"),
        failed_checks=doc.texts("failed_checks"),
        checks=tuple(_check(c) for c in doc.nodes("checks")),
        score=None if score is None else _score(score),
        beat_alignment=None if bas is None else _numbers(BeatAlignment, bas),
    )


def _score(doc: Fields) -> MusicalityScore:
    return MusicalityScore(
        total=doc.number("total"),
        confidence=doc.number("confidence"),
        components=doc.number_map("components"),
        energy_lag_s=doc.number("energy_lag_s"),
        tension_lag_s=doc.number("tension_lag_s"),
    )


def _numbers(kind: type[T], doc: Fields) -> T:
    """A record of numbers only (each field a number of the same name)."""
    return kind(*(doc.number(f.name) for f in fields(kind)))  # type: ignore[arg-type]


def _check(doc: Fields) -> CheckResult:
    return CheckResult(
        doc.text("name"),
        doc.optional_flag("passed"),
        doc.optional_number("value"),
        doc.optional_number("threshold"),
    )


def _catalogue(doc: Fields) -> CatalogueRecord:
    files = doc.node("files")
    entries = {name: files.node(name) for name in files.names()}
    return CatalogueRecord(
        song=doc.text("song"),
        source=doc.text("source"),
        files={n: FileRecord(e.integer("bytes"), e.text("sha256")) for n, e in entries.items()},
    )
