"""The report of a generation folder (cc_motiongen/report/): PNG, self-contained HTML, words."""

from __future__ import annotations

import base64
import json
import re
from dataclasses import replace
from pathlib import Path

import pytest
from stub_model import stub_generation

from cc_motiongen.commands.report import render_report
from cc_motiongen.output.record import METRIC_NAMES, ResultFile, SelectedRecord, read_result
from cc_motiongen.report.figure import HEADLINE_CHARACTERS, _lines
from cc_motiongen.report.summary import headline, refinement_summary
from cc_motiongen.results import Verdict

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def generation(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = stub_generation(tmp_path_factory.mktemp("generation"))
    render_report(out)
    return out


def test_png_and_self_contained_html(generation: Path) -> None:
    png = (generation / "report.png").read_bytes()
    assert png.startswith(PNG_SIGNATURE) and len(png) > 50_000
    page = (generation / "report.html").read_text(encoding="utf-8")
    inlined = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert inlined is not None
    assert base64.b64decode(inlined.group(1)) == png
    assert not re.search(r"<link|<script[^>]*\ssrc=", page)  # the player's script is inline
    assert re.findall(r"https?://[^\s\"'<>]+", page) == ["http://mocap.cs.cmu.edu/"]  # credit
    assert page.count("<tr>") >= 8 + 1 + len(METRIC_NAMES)  # every candidate and metric
    for name in ("velocity_coherence", "energy_match", "BAS music→motion", "diffusion_time_s"):
        assert name in page
    assert "<h2>Phrases</h2>" not in page  # one phrase: no phrase table


def test_html_summary_says_the_refinement_was_kept_and_what_it_cost(generation: Path) -> None:
    page = (generation / "report.html").read_text(encoding="utf-8")
    summary = re.search(r'<p class="summary">([^<]*)</p>', page)
    assert summary is not None
    assert summary.group(1).startswith("Refinement: kept (refined motion passes")
    assert re.search(r"\d+\.\d\d s of \d+\.\d\d s went to refinement", summary.group(1))


def test_report_re_renders_from_the_files_alone(generation: Path) -> None:
    (generation / "report.png").unlink()
    (generation / "report.html").unlink()
    png, page = render_report(generation)
    assert png.read_bytes().startswith(PNG_SIGNATURE) and page.is_file()


def _record(generation: Path, **changes: object) -> ResultFile:
    return replace(read_result(generation / "result.json"), **changes)  # type: ignore[arg-type]


def test_headline_says_plainly_when_nothing_passed(generation: Path) -> None:
    record = read_result(generation / "result.json")
    result = _record(
        generation,
        verdict=Verdict("no_candidate_passed", "none passed"),
        selected=SelectedRecord(index=2, seed=9, passed=False, refined=False),
        metrics=replace(record.metrics, sanity_pass_rate=0.0, num_samples=4, best_score=0.0),
        body_beat=None,
    )
    text = headline(result)
    assert text.startswith("No candidate passed") and "FAILED" in text and "0 of 4" in text
    assert "candidate 2 (seed 9)" in text and "score 0.000" in text


def test_refinement_summary_when_refinement_is_off(generation: Path) -> None:
    record = read_result(generation / "result.json")
    metrics = replace(record.metrics, refinement_time_s=0.0, total_time_s=2.5)
    result = _record(generation, metrics=metrics, refinement=None)
    assert refinement_summary(result) == (
        "Refinement: not attempted; 0.00 s of 2.50 s went to refinement"
    )


def test_a_time_stored_as_null_reads_as_none_spent(generation: Path) -> None:
    record = read_result(generation / "result.json")
    metrics = replace(record.metrics, refinement_time_s=float("nan"), total_time_s=2.5)
    result = _record(generation, metrics=metrics, refinement=None)
    assert refinement_summary(result).endswith("0.00 s of 2.50 s went to refinement")


def test_every_checks_verdict_is_written_beside_its_value(generation: Path) -> None:
    """The candidate table is text in report.html (the picture does not repeat it): each
    check's cell says pass or fail in words, not only by its colour."""
    page = (generation / "report.html").read_text(encoding="utf-8")
    result = json.loads((generation / "result.json").read_text())
    table = page[page.index("<h2>Candidates") : page.index("<h2>Condition")]
    cells = re.findall(r'<td class="(pass|fail|skip)" title="threshold [^"]*">([^<]*)</td>', table)
    checks = [check for c in result["candidates"] for check in c["checks"]]
    assert len(cells) == len(checks) > 0
    marks = {True: "✓", False: "✗"}
    for (css, text), check in zip(cells, checks, strict=True):
        if check["value"] is None:
            assert (css, text) == ("skip", "skipped")
        else:
            assert css == ("pass" if check["passed"] else "fail")
            assert text == f"{marks[check['passed']]} {check['value']:.4g}"


def test_a_long_headline_breaks_after_its_sentences() -> None:
    sentences = [f"Sentence {i} " + "word " * 12 + "end" for i in range(6)]
    text = ". ".join(sentences)
    lines = _lines(text)
    assert lines.replace("\n", " ") == text  # every word kept, in order
    assert len(lines.splitlines()) > 1
    for line in lines.splitlines():
        assert len(line) <= HEADLINE_CHARACTERS
        assert line.startswith("Sentence ")  # broken after a sentence, never inside one
    assert _lines("Short. Headline") == "Short. Headline"
