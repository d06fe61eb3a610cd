"""The generation folder (output/folder.py): strict, repeatable files and their round trip."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from inference_fixtures import condition
from stub_model import BANK, EXPECTED_ORDER, FRAMES, make_sampler, stub_generation

from cc_motiongen.errors import DataError
from cc_motiongen.output.folder import (
    ZIP_EPOCH,
    jsonable,
    load_generation,
    npz_bytes,
    write_generation,
    write_json,
)
from cc_motiongen.output.record import METRIC_NAMES, SelectedRecord
from cc_motiongen.validation.sanity import CHECK_NAMES


@pytest.fixture(scope="module")
def generation(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return stub_generation(tmp_path_factory.mktemp("generation"))


def test_npz_has_fixed_timestamps_and_loads_with_numpy() -> None:
    arrays = {"a": np.arange(5, dtype=np.float32), "b": np.array([True, False])}
    data = npz_bytes(arrays)
    assert data == npz_bytes(dict(arrays))
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        assert {info.date_time for info in archive.infolist()} == {ZIP_EPOCH}
    with np.load(io.BytesIO(data), allow_pickle=False) as npz:
        np.testing.assert_array_equal(npz["a"], arrays["a"])


def test_json_is_strict(tmp_path: Path) -> None:
    doc = {"x": float("nan"), "y": [np.float32(1.5), np.int64(3), np.bool_(True)], "z": np.inf}
    write_json(tmp_path / "r.json", doc)
    text = (tmp_path / "r.json").read_text()
    assert json.loads(text) == {"x": None, "y": [1.5, 3, True], "z": None}
    assert "NaN" not in text and "Infinity" not in text
    assert jsonable(np.zeros(2)) == [0.0, 0.0]


def test_metric_names_are_the_metrics_fields_with_refined_fraction_last() -> None:
    assert METRIC_NAMES[0] == "num_samples" and METRIC_NAMES[-1] == "refined_fraction"
    assert len(METRIC_NAMES) == len(set(METRIC_NAMES)) == 10


def test_generation_folder_round_trip(generation: Path) -> None:
    data = load_generation(generation)
    result = data.result
    doc = json.loads((generation / "result.json").read_text())
    assert list(doc["metrics"]) == list(METRIC_NAMES)
    assert [c.index for c in result.candidates] == EXPECTED_ORDER
    assert result.selected == SelectedRecord(index=3, seed=3, passed=True, refined=True)
    assert result.refinement is not None and result.refinement.accepted
    assert result.verdict.status == "ok"
    assert result.metrics.refined_fraction == 1.0  # one phrase, refined
    assert doc["details"] == {} and "phrases" not in doc  # one phrase: no song fields
    assert result.details is None and result.phrases == ()
    first = result.candidates[0]
    assert first.beat_alignment is not None and first.score is not None
    assert {"music_to_motion", "motion_to_music", "sigma_s", "fps"} == set(
        doc["candidates"][0]["beat_alignment"]
    )
    assert len(first.checks) == len(CHECK_NAMES) and set(first.score.components) >= {"energy_match"}
    assert data.best.shape == (FRAMES, 25) and data.best.dtype == np.float32
    arrays = data.arrays
    assert arrays["motion"].shape == (8, FRAMES, 25)  # store_all
    assert list(arrays["index"]) == EXPECTED_ORDER and list(arrays["seed"]) == EXPECTED_ORDER
    assert np.isnan(arrays["score"][~arrays["passed"]]).all()
    assert float(arrays["audio_fps"]) == pytest.approx(22050 / 512)


def test_without_refinement_the_record_says_so(tmp_path: Path) -> None:
    cond = condition()
    result = make_sampler(BANK, refine=False).generate(cond, FRAMES)
    record = load_generation(write_generation(tmp_path, result, cond)).result
    assert record.refinement is None and record.selected.refined is False
    assert record.metrics.refined_fraction == 0.0
    assert record.metrics.refinement_time_s == 0.0


def test_not_a_generation_folder(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not a generation folder"):
        load_generation(tmp_path)
