"""evaluation.json as typed records (evaluation/document.py): written record == read record, a
document the previous writer wrote (``evaluate --quick``) read back and written again byte for
byte, and one typed error per damage."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from cc_motiongen.errors import DataError
from cc_motiongen.evaluation.document import (
    CellKey,
    CellRecord,
    CvSummary,
    EvaluationDoc,
    FoldSummary,
    MeasuresRecord,
    Metric,
    ProxyPoints,
    ProxyRecord,
    SetRecord,
    SkippedFile,
    metrics_of,
    read_evaluation,
)
from cc_motiongen.evaluation.stats import Estimate
from cc_motiongen.output.folder import jsonable, write_json

QUICK = Path(__file__).parent / "fixtures" / "quick.evaluation.json"


def _bytes(doc: EvaluationDoc) -> bytes:
    return (json.dumps(jsonable(doc.to_json()), indent=2, allow_nan=False) + "\n").encode()


def _document() -> EvaluationDoc:
    """Every kind of record: ground truth, measures, proxies, skipped files, an ablation, a
    compared model, and the folds of --cv."""
    key = CellKey(4, 10, 2.5)
    metrics = metrics_of({"musicality": Estimate(0.5, 0.25, 0.75, 8),
                          "fid_k": Estimate(float("nan"), float("nan"), float("nan"), 8),
                          "raw_pass_rate.jerk_max": Estimate(1.0, 1.0, 1.0, 8)})  # fmt: skip
    cell = CellRecord(4, 10, 2.5, None, 1.5, 11.25, metrics)
    measures = MeasuresRecord({"jerk_max": 430.0, "finite": 0.0}, key,
                              {"jerk_max": (1.0, None, 3.5)}, {"jerk_max": (2.0,)})  # fmt: skip
    points = ProxyPoints((0.3, 0.4), (0.1, None), (40.0, 41.0), (12.0, 13.0), (True, False),
                         (False, False))  # fmt: skip
    proxy = ProxyRecord({"musicality_vs_body_bas": Metric(0.2, -0.5, 0.9, 3)}, 4,
                        {"foot_skate_ratio": 0.95}, (points,))  # fmt: skip
    data = SetRecord("corpus", 3, 15.8, True, "ground truth of this set",
                     (SkippedFile("speech.wav", "not music"),), metrics, measures, proxy,
                     (cell, replace(cell, ablation="no-ranking"),
                      replace(cell, ablation="model:no-attention")))  # fmt: skip
    fold = FoldSummary(0, ("t1", "t2"), ("t0",), ("house",), "trained", 0, 4)
    return EvaluationDoc(
        model="model", compare={"no-attention": "runs/no-attention/model"}, device="cpu",
        created="2026-01-01T00:00:00+00:00", command="cc-motiongen evaluate --cv 2",
        grid=((4,), (10,), (2.5,)), base_cell=key, ablations=("no-ranking",), seeds=(0, 1),
        bas_sigma_s=0.1, bas_fps=30.0, reference="built-in corpus", reference_phrases=42,
        body_reference=None, sets={"fold-0": data}, wall_s=12.5,
        cv=CvSummary(2, "track", 0, "corpus", ("t9",), (fold,)),
    )  # fmt: skip


def test_the_record_read_back_is_the_record_written(tmp_path: Path) -> None:
    doc = _document()
    write_json(tmp_path / "evaluation.json", doc.to_json())
    read = read_evaluation(tmp_path / "evaluation.json")
    assert read == doc
    assert read.sets["fold-0"].cells[0].metrics["fid_k"] == Metric(None, None, None, 8)
    assert (tmp_path / "evaluation.json").read_bytes() == _bytes(read)


def test_a_document_of_the_previous_writer_is_written_again_byte_for_byte() -> None:
    raw = QUICK.read_bytes()
    doc = read_evaluation(raw, QUICK.name)
    assert doc.ignored == () and doc.cv is None
    record = doc.sets["data"]
    assert record.proxy_validation is not None and record.measures.ground_truth is not None
    assert record.cells[0].metrics["musicality"].n == record.n_phrases
    assert _bytes(doc) == raw


def test_unknown_top_level_keys_are_named_and_not_written_back() -> None:
    doc = json.loads(QUICK.read_text())
    doc["from_a_newer_version"] = 1
    read = read_evaluation(json.dumps(doc).encode())
    assert read.ignored == ("from_a_newer_version",)
    assert "from_a_newer_version" not in read.to_json()


def _damaged(path: tuple[str | int, ...], value: object) -> bytes:
    doc = json.loads(QUICK.read_text())
    place = doc
    for step in path[:-1]:
        place = place[step]
    if value is DROP:
        del place[path[-1]]
    else:
        place[path[-1]] = value
    return json.dumps(doc).encode()


DROP = object()  # the damage that removes the key


@pytest.mark.parametrize(
    ("path", "value", "key", "expected", "found"),
    [
        (("sets",), DROP, "sets", "an object", "absent"),
        (("schema_version",), 2, "schema_version", "1", "2"),
        (("grid", "steps"), [10.5], "grid.steps[0]", "an integer", "float 10.5"),
        (("sets", "data", "cells", 0, "metrics", "musicality", "n"), "3",
         "sets.data.cells[0].metrics.musicality.n", "an integer", "str '3'"),
        (("sets", "data", "cells", 0, "ablation"), 1, "sets.data.cells[0].ablation",
         "text or null", "int 1"),
        (("sets", "data", "measures", "generated", "jerk_max"), "x",
         "sets.data.measures.generated.jerk_max", "a list", "str 'x'"),
        (("sets", "data", "proxy_validation", "points", 0, "sanity_pass"), [1],
         "sets.data.proxy_validation.points[0].sanity_pass[0]", "true or false", "int 1"),
        (("sets", "data", "has_ground_truth"), "yes", "sets.data.has_ground_truth",
         "true or false", "str 'yes'"),
        (("reference",), "built-in", "reference", "an object", "str 'built-in'"),
    ],
)  # fmt: skip
def test_each_damage_is_a_data_error_naming_file_key_expected_and_found(
    path: tuple[str | int, ...], value: object, key: str, expected: str, found: str
) -> None:
    with pytest.raises(DataError) as caught:
        read_evaluation(_damaged(path, value), "OUT/evaluation.json")
    error = caught.value
    assert error.file == "OUT/evaluation.json" and error.key == key
    assert expected in str(error.expected) and found in str(error.found)
