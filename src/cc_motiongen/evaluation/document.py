"""evaluation.json as typed records: :class:`EvaluationDoc`, written by
:meth:`EvaluationDoc.to_json` and read back, strictly, by :func:`read_evaluation`
(docs/evaluation.md has what each figure means).

The document: the header (model, device, command, grid, base cell, ablations, seeds, BAS
settings, reference sets), then per evaluation set a :class:`SetRecord` (its source and
phrases, files skipped, the ground truth's metrics, the constraint measures of the base cell's
candidates, the latent proxies against the decoded body, and one :class:`CellRecord` per cell
and ablation), and for ``--cv`` the folds (:class:`CvSummary`). Every metric is a
:class:`Metric`: a value with its bootstrap interval and n; metric names are open (one per
check, score component and channel: ``raw_pass_rate.<check>``, ...), so a record's metrics are
a mapping of names to :class:`Metric`.

Strict JSON has no NaN: a non-finite figure is written as null and read back as None. Reading
is strict: a missing or ill-typed key is a :class:`~cc_motiongen.errors.DataError` naming the
file, the key's whole path, what was expected and what was found; top-level keys this version
does not know are not read (their names are kept in :attr:`EvaluationDoc.ignored`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from cc_motiongen import manifest
from cc_motiongen.errors import DataError
from cc_motiongen.evaluation.stats import Estimate, stored_float
from cc_motiongen.output.fields import Fields

SCHEMA_VERSION = 1
Json = dict[str, object]


@dataclass(frozen=True)
class Metric:
    """One figure as stored: its value and bootstrap interval (None where not finite) and n."""

    value: float | None
    low: float | None
    high: float | None
    n: int

    @classmethod
    def of(cls, estimate: Estimate) -> Metric:
        """The stored form of an estimate (NaN and inf as None)."""
        e = estimate
        return cls(stored_float(e.value), stored_float(e.low), stored_float(e.high), int(e.n))

    def to_json(self) -> Json:
        return {"value": self.value, "low": self.low, "high": self.high, "n": self.n}

    @classmethod
    def read(cls, doc: Fields) -> Metric:
        return cls(
            doc.optional_number("value"),
            doc.optional_number("low"),
            doc.optional_number("high"),
            doc.integer("n"),
        )


Metrics = Mapping[str, Metric]


def metrics_of(estimates: Mapping[str, Estimate]) -> dict[str, Metric]:
    """Estimates as stored metrics, in name order."""
    return {k: Metric.of(v) for k, v in sorted(estimates.items())}


def _metrics_json(metrics: Metrics) -> Json:
    return {k: m.to_json() for k, m in metrics.items()}


def _read_metrics(doc: Fields) -> Metrics:
    return {k: Metric.read(doc.node(k)) for k in doc.names()}


@dataclass(frozen=True)
class CellKey:
    """A cell of the grid: candidates x DDIM steps x guidance."""

    candidates: int
    steps: int
    guidance: float

    def to_json(self) -> Json:
        return {"candidates": self.candidates, "steps": self.steps, "guidance": self.guidance}

    @classmethod
    def read(cls, doc: Fields) -> CellKey:
        return cls(doc.integer("candidates"), doc.integer("steps"), doc.number("guidance"))


@dataclass(frozen=True)
class CellRecord:
    """One cell (or ablation) of a set: its place, its time, its metrics."""

    candidates: int
    steps: int
    guidance: float
    ablation: str | None
    wall_s: float
    seconds_per_minute: float
    metrics: Metrics

    @property
    def key(self) -> CellKey:
        return CellKey(self.candidates, self.steps, self.guidance)

    def to_json(self) -> Json:
        return {
            **self.key.to_json(),
            "ablation": self.ablation,
            "wall_s": self.wall_s,
            "seconds_per_minute": self.seconds_per_minute,
            "metrics": _metrics_json(self.metrics),
        }

    @classmethod
    def read(cls, doc: Fields) -> CellRecord:
        key = CellKey.read(doc)
        return cls(
            key.candidates,
            key.steps,
            key.guidance,
            doc.optional_text("ablation"),
            doc.number("wall_s"),
            doc.number("seconds_per_minute"),
            _read_metrics(doc.node("metrics")),
        )


Values = Mapping[str, tuple[float | None, ...]]


@dataclass(frozen=True)
class MeasuresRecord:
    """The constraint measures of every raw candidate of the base cell (first seed) and of
    ground truth (None without), with the checks' thresholds: the histograms of the page."""

    thresholds: Mapping[str, float | None]
    cell: CellKey
    generated: Values
    ground_truth: Values | None

    def to_json(self) -> Json:
        return {
            "thresholds": dict(self.thresholds),
            "cell": self.cell.to_json(),
            "generated": _values_json(self.generated),
            "ground_truth": None if self.ground_truth is None else _values_json(self.ground_truth),
        }

    @classmethod
    def read(cls, doc: Fields) -> MeasuresRecord:
        thresholds = doc.node("thresholds")
        truth = doc.optional_node("ground_truth")
        return cls(
            {k: thresholds.optional_number(k) for k in thresholds.names()},
            CellKey.read(doc.node("cell")),
            _read_values(doc.node("generated")),
            None if truth is None else _read_values(truth),
        )


def _values_json(values: Values) -> Json:
    return {k: list(v) for k, v in values.items()}


def _read_values(doc: Fields) -> Values:
    return {k: doc.optional_numbers(k) for k in doc.names()}


@dataclass(frozen=True)
class ProxyPoints:
    """One phrase's candidates: the latent proxies and the decoded body's measures."""

    musicality: tuple[float | None, ...]
    body_bas: tuple[float | None, ...]
    jerk: tuple[float | None, ...]
    body_jitter: tuple[float | None, ...]
    sanity_pass: tuple[bool, ...]
    body_pass: tuple[bool, ...]

    def to_json(self) -> Json:
        return {name: list(getattr(self, name)) for name in PROXY_POINT_NAMES}

    @classmethod
    def read(cls, doc: Fields) -> ProxyPoints:
        return cls(
            musicality=doc.optional_numbers("musicality"),
            body_bas=doc.optional_numbers("body_bas"),
            jerk=doc.optional_numbers("jerk"),
            body_jitter=doc.optional_numbers("body_jitter"),
            sanity_pass=_flags(doc, "sanity_pass"),
            body_pass=_flags(doc, "body_pass"),
        )


PROXY_POINT_NAMES = ("musicality", "body_bas", "jerk", "body_jitter", "sanity_pass", "body_pass")


def _flags(doc: Fields, name: str) -> tuple[bool, ...]:
    values = doc.items(name)
    for i, v in enumerate(values):
        if not isinstance(v, bool):
            raise doc.fail(f"{name}[{i}]", "true or false", f"{type(v).__name__} {v!r}")
    return tuple(bool(v) for v in values)


@dataclass(frozen=True)
class ProxyRecord:
    """``proxy_validation``: do the latent proxies follow the decoded body? The estimates
    (``musicality_vs_body_bas``, ``jerk_vs_body_jitter``, ``sanity_vs_body``), the candidates
    per phrase, the body's bounds and the scatter points."""

    estimates: Metrics
    candidates: int
    body_bounds: Mapping[str, float]
    points: tuple[ProxyPoints, ...]

    def to_json(self) -> Json:
        return {
            **_metrics_json(self.estimates),
            "candidates": self.candidates,
            "body_bounds": dict(self.body_bounds),
            "points": [p.to_json() for p in self.points],
        }

    @classmethod
    def read(cls, doc: Fields) -> ProxyRecord:
        names = [k for k in doc.names() if k not in ("candidates", "body_bounds", "points")]
        return cls(
            {k: Metric.read(doc.node(k)) for k in names},
            doc.integer("candidates"),
            doc.number_map("body_bounds"),
            tuple(ProxyPoints.read(p) for p in doc.nodes("points")),
        )


@dataclass(frozen=True)
class SkippedFile:
    """A file of a set that was not evaluated, and why."""

    file: str
    reason: str


@dataclass(frozen=True)
class SetRecord:
    """One evaluation set (module docstring)."""

    source: str
    n_phrases: int
    music_s: float
    has_ground_truth: bool
    fid_against: str
    skipped: tuple[SkippedFile, ...]
    ground_truth: Metrics | None
    measures: MeasuresRecord
    proxy_validation: ProxyRecord | None
    cells: tuple[CellRecord, ...]

    def to_json(self) -> Json:
        truth, proxy = self.ground_truth, self.proxy_validation
        return {
            "source": self.source,
            "n_phrases": self.n_phrases,
            "music_s": self.music_s,
            "has_ground_truth": self.has_ground_truth,
            "fid_against": self.fid_against,
            "skipped": [{"file": s.file, "reason": s.reason} for s in self.skipped],
            "ground_truth": None if truth is None else _metrics_json(truth),
            "measures": self.measures.to_json(),
            "proxy_validation": None if proxy is None else proxy.to_json(),
            "cells": [c.to_json() for c in self.cells],
        }

    @classmethod
    def read(cls, doc: Fields) -> SetRecord:
        truth, proxy = doc.optional_node("ground_truth"), doc.optional_node("proxy_validation")
        return cls(
            source=doc.text("source"),
            n_phrases=doc.integer("n_phrases"),
            music_s=doc.number("music_s"),
            has_ground_truth=doc.flag("has_ground_truth"),
            fid_against=doc.text("fid_against"),
            skipped=tuple(
                SkippedFile(s.text("file"), s.text("reason")) for s in doc.nodes("skipped")
            ),
            ground_truth=None if truth is None else _read_metrics(truth),
            measures=MeasuresRecord.read(doc.node("measures")),
            proxy_validation=None if proxy is None else ProxyRecord.read(proxy),
            cells=tuple(CellRecord.read(c) for c in doc.nodes("cells")),
        )


@dataclass(frozen=True)
class FoldSummary:
    """One fold of ``--cv``: its tracks, how its model came to be, its steps."""

    index: int
    train_tracks: tuple[str, ...]
    test_tracks: tuple[str, ...]
    test_styles: tuple[str, ...]
    status: str
    start_step: int
    model_step: int

    def to_json(self) -> Json:
        return {
            "index": self.index,
            "train_tracks": list(self.train_tracks),
            "test_tracks": list(self.test_tracks),
            "test_styles": list(self.test_styles),
            "status": self.status,
            "start_step": self.start_step,
            "model_step": self.model_step,
        }

    @classmethod
    def read(cls, doc: Fields) -> FoldSummary:
        return cls(
            doc.integer("index"),
            doc.texts("train_tracks"),
            doc.texts("test_tracks"),
            doc.texts("test_styles"),
            doc.text("status"),
            doc.integer("start_step"),
            doc.integer("model_step"),
        )


@dataclass(frozen=True)
class CvSummary:
    """``cv``: the folds' k, grouping and seed, the corpus, its tracks without motion, and
    each fold."""

    k: int
    by: str
    seed: int
    data: str
    tracks_without_motion: tuple[str, ...]
    folds: tuple[FoldSummary, ...]

    def to_json(self) -> Json:
        return {
            "k": self.k,
            "by": self.by,
            "seed": self.seed,
            "data": self.data,
            "tracks_without_motion": list(self.tracks_without_motion),
            "folds": [f.to_json() for f in self.folds],
        }

    @classmethod
    def read(cls, doc: Fields) -> CvSummary:
        return cls(
            doc.integer("k"),
            doc.text("by"),
            doc.integer("seed"),
            doc.text("data"),
            doc.texts("tracks_without_motion"),
            tuple(FoldSummary.read(f) for f in doc.nodes("folds")),
        )


@dataclass(frozen=True)
class EvaluationDoc:
    """The whole of evaluation.json (module docstring)."""

    model: str
    compare: dict[str, str]
    device: str
    created: str
    command: str
    grid: tuple[tuple[int, ...], tuple[int, ...], tuple[float, ...]]  # candidates, steps, guidance
    base_cell: CellKey
    ablations: tuple[str, ...]
    seeds: tuple[int, ...]
    bas_sigma_s: float
    bas_fps: float
    reference: str  # its description
    reference_phrases: int
    body_reference: str | None
    sets: dict[str, SetRecord]
    wall_s: float
    cv: CvSummary | None = None
    schema_version: int = SCHEMA_VERSION
    ignored: tuple[str, ...] = ()  # unknown top-level keys found when read (not written back)

    def header(self) -> Json:
        """The document's header as JSON holds it (every key before ``sets``)."""
        candidates, steps, guidance = self.grid
        return {
            "schema_version": self.schema_version,
            "model": self.model,
            "compare": dict(self.compare),
            "device": self.device,
            "created": self.created,
            "command": self.command,
            "grid": {
                "candidates": list(candidates),
                "steps": list(steps),
                "guidance": list(guidance),
            },
            "base_cell": self.base_cell.to_json(),
            "ablations": list(self.ablations),
            "seeds": list(self.seeds),
            "bas": {"sigma_s": self.bas_sigma_s, "fps": self.bas_fps},
            "reference": {"description": self.reference, "n_phrases": self.reference_phrases},
            "body_reference": self.body_reference,
        }

    def to_json(self) -> Json:
        doc = self.header()
        doc["sets"] = {name: s.to_json() for name, s in self.sets.items()}
        doc["wall_s"] = self.wall_s
        if self.cv is not None:
            doc["cv"] = self.cv.to_json()
        return doc


KNOWN_KEYS = (
    "schema_version",
    "model",
    "compare",
    "device",
    "created",
    "command",
    "grid",
    "base_cell",
    "ablations",
    "seeds",
    "bas",
    "reference",
    "body_reference",
    "sets",
    "wall_s",
    "cv",
)


def read_evaluation(
    source: str | Path | bytes, file: str | Path = "evaluation.json"
) -> EvaluationDoc:
    """evaluation.json read back as an :class:`EvaluationDoc`, strictly: ``source`` is its
    path or its bytes (``file`` then names it in errors)."""
    if not isinstance(source, bytes):
        file, source = source, Path(source).read_bytes()
    return evaluation_from(Fields(manifest.parse_json(source, file, DataError), file))


def evaluation_from(doc: Fields) -> EvaluationDoc:
    """The document of ``doc`` (evaluation.json, or a fold's ``evaluation`` under ``--cv``)."""
    version = doc.integer("schema_version")
    if version != SCHEMA_VERSION:
        raise doc.fail(
            "schema_version", str(SCHEMA_VERSION), str(version), "evaluation.json of another schema"
        )
    grid, bas, ref = doc.node("grid"), doc.node("bas"), doc.node("reference")
    compare = doc.node("compare")
    sets = doc.node("sets")
    cv = doc.node("cv") if doc.has("cv") else None
    return EvaluationDoc(
        model=doc.text("model"),
        compare={k: compare.text(k) for k in compare.names()},
        device=doc.text("device"),
        created=doc.text("created"),
        command=doc.text("command"),
        grid=(grid.integers("candidates"), grid.integers("steps"), grid.numbers("guidance")),
        base_cell=CellKey.read(doc.node("base_cell")),
        ablations=doc.texts("ablations"),
        seeds=doc.integers("seeds"),
        bas_sigma_s=bas.number("sigma_s"),
        bas_fps=bas.number("fps"),
        reference=ref.text("description"),
        reference_phrases=ref.integer("n_phrases"),
        body_reference=doc.optional_text("body_reference"),
        sets={name: SetRecord.read(sets.node(name)) for name in sets.names()},
        wall_s=doc.number("wall_s"),
        cv=None if cv is None else CvSummary.read(cv),
        schema_version=version,
        ignored=tuple(k for k in doc.names() if k not in KNOWN_KEYS),
    )
