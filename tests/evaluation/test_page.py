"""The evaluation page (evaluation/page.py, evaluation/plots.py): a realistic
document of two sets renders every cell's numbers with their intervals, the skipped files and
one inline PNG per expected figure, with no network URL; a minimal document renders too; the
write is atomic; a malformed document is a typed error naming the key. Each document is
written as evaluation.json holds it and read back (evaluation/document.py) before rendering."""

from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cc_motiongen.errors import DataError
from cc_motiongen.evaluation.document import EvaluationDoc, Metric, read_evaluation
from cc_motiongen.evaluation.page import (
    interval_text,
    render_evaluation_html,
    set_figures,
    write_evaluation_html,
)
from cc_motiongen.evaluation.plots import ablation_bars, finite_values, histogram_edges

REFERENCE = "built-in corpus at seed 0 and the bundled mocap (as https://example.org/aist)"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
IMG = re.compile(r'<img alt="([^"]*)" src="data:image/png;base64,([A-Za-z0-9+/=]+)">')
CHECKS = ("jerk_max", "quaternion_norm", "phase_range", "velocity_coherence")
ABLATIONS = ("no-ranking", "no-sanity", "thresholds-x0.75", "no-refinement", "model:no-attention")
SKIPPED = [
    {"file": "speech_clip.wav", "reason": "not music: no stable tempo"},
    {"file": "broken.mp3", "reason": "cannot decode audio"},
]


def _metric(rng: np.random.Generator, n: int = 12, scale: float = 1.0) -> dict[str, Any]:
    value = float(rng.uniform(0.1, 0.9)) * scale
    return {"value": value, "low": value - 0.05 * scale, "high": value + 0.04 * scale, "n": n}


def _cell(rng: np.random.Generator, c: int, s: int, g: float, ablation: str | None) -> dict:
    """A cell with every metric: the main ones, FID on its own scale, a null one (fid_g), the
    per-check pass rates and a musicality component."""
    names = ["raw_pass_rate", "selected_pass_rate", "refined_fraction", "musicality"]
    names += ["musicality_single", "musicality_unconditional", "musicality_mismatched"]
    names += ["bas_music_to_motion", "bas_motion_to_music", "div_k", "div_g", "div_k_candidates"]
    metrics = {name: _metric(rng) for name in names}
    metrics["fid_k"] = _metric(rng, scale=40.0)
    metrics["fid_g"] = {"value": None, "low": None, "high": None, "n": 0}
    metrics.update({f"raw_pass_rate.{check}": _metric(rng) for check in CHECKS})
    metrics["musicality.beat_alignment"] = _metric(rng)
    wall = 0.01 * c * s + 0.5
    return {
        "candidates": c,
        "steps": s,
        "guidance": g,
        "ablation": ablation,
        "wall_s": wall,
        "seconds_per_minute": wall * 6.0,
        "metrics": metrics,
    }


def _cells(rng: np.random.Generator, ablations: tuple[str, ...]) -> list[dict[str, Any]]:
    grid = [(c, s, g) for c in (1, 4) for s in (10, 20) for g in (0.0, 2.5)]
    cells = [_cell(rng, c, s, g, None) for c, s, g in grid]
    return cells + [_cell(rng, 4, 20, 2.5, ablation) for ablation in ablations]


def _measures(rng: np.random.Generator, truth: bool) -> dict[str, Any]:
    spread = [*(10.0 ** rng.uniform(-3, 2, size=60)), None, None, 0.0]  # inf is stored as null
    generated = {
        "jerk_max": spread,
        "quaternion_norm": list(rng.uniform(0, 0.01, size=60)),
        "phase_range": [0.0] * 40,
        "velocity_coherence": [None, None],
    }
    return {
        "thresholds": {"jerk_max": 50.0, "quaternion_norm": 0.005, "phase_range": 0.02},
        "cell": {"candidates": 4, "steps": 20, "guidance": 2.5},
        "generated": generated,
        "ground_truth": {k: list(rng.uniform(0, 1, 30)) for k in generated} if truth else None,
    }


NO_MEASURES = {
    "thresholds": {},
    "cell": {"candidates": 1, "steps": 10, "guidance": 2.5},
    "generated": {},
    "ground_truth": None,
}


def _set(source: str, n: int, cells: list[dict[str, Any]], **more: Any) -> dict[str, Any]:
    """A set as evaluation.json holds it: no ground truth, measures or proxies unless given."""
    doc = {"source": source, "n_phrases": n, "music_s": 8.0 * n, "has_ground_truth": False,
           "fid_against": "reference", "skipped": [], "ground_truth": None,
           "measures": NO_MEASURES, "proxy_validation": None, "cells": cells}  # fmt: skip
    return doc | more


def document_json(sets: dict[str, Any], **header: Any) -> dict[str, Any]:
    """A whole document as evaluation.json holds it."""
    return {
        "schema_version": 1,
        "model": "src/cc_motiongen/assets/model",
        "compare": {},
        "device": "AMD EPYC (avx2)",
        "created": "2025-01-01T00:00:00+00:00",
        "command": "cc-motiongen evaluate --data data --audio-dir music",
        "grid": {"candidates": [1, 4], "steps": [10, 20], "guidance": [0.0, 2.5]},
        "base_cell": {"candidates": 4, "steps": 20, "guidance": 2.5},
        "ablations": list(ABLATIONS),
        "seeds": [0],
        "bas": {"sigma_s": 0.1, "fps": 30.0},
        "reference": {"description": REFERENCE, "n_phrases": 40},
        "body_reference": None,
        **header,
        "sets": sets,
        "wall_s": 12.5,
    }


def _read(doc: dict[str, Any]) -> EvaluationDoc:
    return read_evaluation(json.dumps(doc, allow_nan=False).encode(), "evaluation.json")


def full_json() -> dict[str, Any]:
    rng = np.random.default_rng(0)
    truth = {"musicality": _metric(rng), "bas_music_to_motion": _metric(rng)}
    data = _set("data/held_out", 12, _cells(rng, ABLATIONS), has_ground_truth=True,
                fid_against="ground truth of this set", ground_truth=truth,
                measures=_measures(rng, truth=True))  # fmt: skip
    audio = _set("../shared/data/music", 7, _cells(rng, ()), skipped=SKIPPED,
                 measures=_measures(rng, truth=False))  # fmt: skip
    return document_json({"data": data, "audio_dir": audio})


def full_document() -> EvaluationDoc:
    return _read(full_json())


def minimal_json() -> dict[str, Any]:
    cell = {"candidates": 1, "steps": 10, "guidance": 2.5, "ablation": None, "wall_s": 1.5}
    metric = {"value": 1.0, "low": None, "high": None, "n": 1}
    cell |= {"seconds_per_minute": 11.25, "metrics": {"raw_pass_rate": metric}}
    return document_json({"audio_dir": _set("music", 1, [cell])}, model="m")


def minimal_document() -> EvaluationDoc:
    return _read(minimal_json())


def _images(page: str) -> list[tuple[str, bytes]]:
    return [(alt, base64.b64decode(data)) for alt, data in IMG.findall(page)]


class _Nesting(HTMLParser):
    """Fails on a closing tag that does not close the innermost open element."""

    VOID = frozenset({"meta", "img", "br", "hr", "link", "input"})

    def __init__(self) -> None:
        super().__init__()
        self.open: list[str] = []

    def handle_starttag(self, tag: str, attrs: Any) -> None:
        if tag not in self.VOID:
            self.open.append(tag)

    def handle_endtag(self, tag: str) -> None:
        assert self.open and self.open[-1] == tag, f"</{tag}> closes {self.open[-1:]}"
        self.open.pop()


@pytest.fixture(scope="module")
def full() -> tuple[EvaluationDoc, str]:
    """The realistic document and its page, rendered once for the tests that read it."""
    doc = full_document()
    return doc, render_evaluation_html(doc)


def test_full_document_shows_every_set_cell_interval_and_skipped_file(full: Any) -> None:
    doc, page = full
    assert page.startswith("<!doctype html>") and page.rstrip().endswith("</body></html>")
    parser = _Nesting()
    parser.feed(page.split(">", 1)[1])  # after the doctype
    assert parser.open == []
    assert page.count("<section") == 2
    for name, record in doc.sets.items():
        assert f"<h2>Set {name}</h2>" in page
        assert f"{record.n_phrases} phrases from {record.source}" in page
        for cell in record.cells:
            for metric in cell.metrics.values():
                if metric.value is not None:
                    assert _text(metric) in page
    truth = doc.sets["data"].ground_truth
    assert truth is not None
    for metric in truth.values():
        assert _text(metric) in page
    assert "<td>–</td>" in page  # fid_g is null in every cell
    for skipped in SKIPPED:
        assert skipped["file"] in page and skipped["reason"] in page
    for text in (doc.model, doc.device, doc.command, doc.created):
        assert text in page
    assert "no ground truth in this set" in page  # the audio set
    assert "<h4>raw_pass_rate.*</h4>" in page and "<h4>musicality.*</h4>" in page  # families
    assert "<th>raw_pass_rate.jerk_max</th>" in page
    assert "<th>musicality.beat_alignment</th>" in page


def _text(metric: Metric) -> str:
    low, high = f"{metric.low:.3f}", f"{metric.high:.3f}"
    return f"{metric.value:.3f} [{low}, {high}] ({metric.n})"


def test_one_png_per_expected_figure(full: Any) -> None:
    _, page = full
    images = _images(page)
    assert page.count("<img") == len(images)
    alts = [alt for alt, _ in images]
    grid = ["raw pass rate against candidates", "musicality and BAS against steps"]
    grid += ["quality-latency frontier"]
    expected = [f"data: {c}" for c in [*grid, "ablations", "constraint measures"]]
    expected += [f"audio_dir: {c}" for c in [*grid, "constraint measures"]]  # no ablations there
    assert alts == expected
    for _, png in images:
        assert png.startswith(PNG_SIGNATURE) and len(png) > 1000


def test_no_network_url_and_no_script(full: Any) -> None:
    _, page = full
    assert REFERENCE in page  # a URL in the document's words stays words
    attributes = re.findall(r'\b(?:src|href)\s*=\s*["\']?([^"\'\s>]*)', page, flags=re.I)
    assert attributes, "the page has images and links"
    assert not [a for a in attributes if a.lower().startswith(("http:", "https:", "//"))]
    assert "<script" not in page.lower() and "<link" not in page.lower()
    assert all(a.startswith(("data:image/png;base64,", "#set-")) for a in attributes)


def test_minimal_document_renders_with_grid_figures_only() -> None:
    page = render_evaluation_html(minimal_document())
    assert [alt for alt, _ in _images(page)] == [
        "audio_dir: raw pass rate against candidates",
        "audio_dir: musicality and BAS against steps",
        "audio_dir: quality-latency frontier",
    ]
    assert "1.000 [–, –] (1)" in page  # an interval not given reads "–"
    assert "no file skipped" in page and "no ground truth" in page


def test_a_set_without_cells_and_cells_without_intervals_render() -> None:
    doc = minimal_json()
    doc["sets"]["empty"] = _set("x", 0, [])
    bare = dict(doc["sets"]["audio_dir"]["cells"][0], metrics={})  # a cell with no metrics
    bare["metrics"]["musicality"] = {"value": 0.25, "low": None, "high": None, "n": 3}
    doc["sets"]["bare"] = _set("x", 1, [bare, dict(bare, steps=20, metrics={})])
    page = render_evaluation_html(_read(doc))
    assert "<h2>Set empty</h2>" in page and "no cells" in page
    assert "0.250 [–, –] (3)" in page
    assert [alt for alt, _ in _images(page) if alt.startswith("empty")] == []
    assert len([alt for alt, _ in _images(page) if alt.startswith("bare")]) == 3


def test_a_set_of_ablations_only_draws_bars_without_the_grid() -> None:
    doc = minimal_json()
    doc["sets"]["audio_dir"]["cells"][0]["ablation"] = "no-ranking"
    record = _read(doc).sets["audio_dir"]
    assert [c for c, _ in set_figures("audio_dir", record)] == ["ablations"]
    assert ablation_bars(list(record.cells)) == [("c1 s10 g2.5 no-ranking", record.cells[0])]


def test_ablations_stand_beside_the_cell_they_modify() -> None:
    cells = list(full_document().sets["data"].cells)
    labels = [label for label, _ in ablation_bars(cells)]
    assert labels == ["none", *ABLATIONS]
    base = ablation_bars(cells)[0][1]
    assert (base.candidates, base.steps, base.guidance, base.ablation) == (4, 20, 2.5, None)


def test_spread_measures_get_log_bins_and_off_scale_values_are_counted() -> None:
    values, off = finite_values([1e-3, 0.5, None, float("inf"), float("nan"), 40.0])
    assert off == 3 and values.tolist() == [1e-3, 0.5, 40.0]
    edges, log = histogram_edges(values, 50.0)
    assert log and edges[0] == pytest.approx(1e-3) and edges[-1] == pytest.approx(50.0)
    edges, log = histogram_edges(np.zeros(10), 0.02)
    assert not log and edges[0] == 0.0 and edges[-1] == pytest.approx(0.02)


def test_interval_text_of_null_and_absent_values() -> None:
    assert interval_text(Metric(None, None, None, 0)) == "–"
    assert interval_text(None) == "–"
    assert interval_text(Metric(0.5, 0.25, 0.75, 8)) == "0.500 [0.250, 0.750] (8)"


def test_write_is_atomic_and_round_trips(tmp_path: Path) -> None:
    doc = minimal_document()  # as read from evaluation.json
    target = tmp_path / "evaluation.html"
    target.write_text("old")
    assert write_evaluation_html(doc, target) == target
    assert target.read_text(encoding="utf-8") == render_evaluation_html(doc)
    assert [p.name for p in tmp_path.iterdir()] == ["evaluation.html"]


@pytest.mark.parametrize(
    ("mutate", "key"),
    [
        (lambda d: d.pop("sets"), "sets"),
        (lambda d: d.update(schema_version=2), "schema_version"),
        (lambda d: d["sets"]["audio_dir"].update(cells={"a": 1}), "sets.audio_dir.cells"),
        (lambda d: d["sets"]["audio_dir"]["cells"][0].pop("wall_s"),
         "sets.audio_dir.cells[0].wall_s"),
        (lambda d: d["sets"]["audio_dir"]["cells"][0]["metrics"]["raw_pass_rate"].update(n="1"),
         "sets.audio_dir.cells[0].metrics.raw_pass_rate.n"),
    ],
)  # fmt: skip
def test_malformed_document_is_a_data_error_naming_the_key(mutate: Any, key: str) -> None:
    doc = minimal_json()
    mutate(doc)
    with pytest.raises(DataError) as error:
        _read(doc)
    assert error.value.key == key and error.value.file == "evaluation.json"
