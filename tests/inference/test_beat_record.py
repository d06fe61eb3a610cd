"""Beat confidence in the record: result.json, the status and the report's words."""

from __future__ import annotations

import json

import numpy as np
from inference_fixtures import condition
from stub_model import BANK, FRAMES, make_sampler

from cc_motiongen.output.folder import write_generation
from cc_motiongen.output.record import read_result
from cc_motiongen.report.summary import headline
from cc_motiongen.results import BEAT_DEPENDENT, with_beat_confidence

LEVEL = 0.06


def generated():
    return make_sampler(BANK).generate(condition(), FRAMES)


def test_below_the_level_the_status_warns_and_the_motion_is_kept(tmp_path) -> None:
    result = generated()
    assert result.verdict.status == "ok"
    noisy = with_beat_confidence(result, 0.025, LEVEL)
    assert noisy.verdict.status == "no_steady_beat"
    assert "no steady beat found" in noisy.verdict.message
    assert np.array_equal(noisy.best.motion, result.best.motion)
    write_generation(tmp_path, noisy, condition(), store_all=False)
    doc = json.loads((tmp_path / "result.json").read_text())
    assert doc["status"] == "no_steady_beat"
    assert doc["beat"] == {
        "confidence": 0.025,
        "level": LEVEL,
        "steady": False,
        "unreliable": list(BEAT_DEPENDENT),
    }
    text = headline(read_result(tmp_path / "result.json"))
    assert "NO steady beat" in text and "phase_rate" in text


def test_a_steady_beat_keeps_the_status_and_is_stated(tmp_path) -> None:
    steady = with_beat_confidence(generated(), 0.63, LEVEL)
    assert steady.verdict.status == "ok"
    write_generation(tmp_path, steady, condition(), store_all=False)
    doc = json.loads((tmp_path / "result.json").read_text())
    assert doc["beat"]["steady"] is True and doc["beat"]["unreliable"] == []
    assert "Beat: steady; beat confidence 0.630" in headline(read_result(tmp_path / "result.json"))


def test_a_failed_motion_keeps_its_failure_status() -> None:
    failing = make_sampler([BANK[0]], num_candidates=1).generate(condition(), FRAMES)
    assert failing.verdict.status == "no_candidate_passed"
    assert with_beat_confidence(failing, 0.01, LEVEL).verdict.status == "no_candidate_passed"
