"""The report page of a generation, ``report.html``.

Self-contained: it loads nothing from the network (the one link is the motion-capture credit).
The verdict and a summary of what refinement did and cost come first; then the dance player
(report/player.py: the decoded skeleton on a canvas with the music and the beat timeline, its
script and data inline), the PNG (report/figure.py, inlined as base64), the metrics, the
refinement record, for a song a table of its phrases (drawn, passed as drawn, refined, times),
every candidate (each check's verdict and value, its threshold on hover; the picture does not
repeat this table), the condition and the sampling settings. Every table sits in a
``.table-wrap`` box that scrolls sideways inside the page, so a wide table never widens the page.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping
from dataclasses import asdict

from cc_motiongen.output.folder import ReportData
from cc_motiongen.output.record import ResultFile
from cc_motiongen.report.player import PLAYER_CSS
from cc_motiongen.report.summary import (
    PHRASE_HEADER,
    body_beat_summary,
    fmt,
    phrase_rows,
    refinement_summary,
    score_columns,
)

STYLE = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#212121}
table{border-collapse:collapse;font-size:12px;margin:.5em 0}
td,th{border:1px solid #bdbdbd;padding:2px 6px;text-align:right}
th{background:#f5f5f5} .pass{background:#c8e6c9} .fail{background:#ffcdd2}
.skip{background:#eeeeee;color:#757575} .status{font-size:1.1em;padding:.4em;border-radius:4px}
img{max-width:100%}
.table-wrap{max-width:100%;overflow-x:auto}
.phrases td:nth-child(8){text-align:left;white-space:normal;min-width:14em}
.credit{color:#757575;font-size:.85em}
"""
MARKS = {"pass": "✓", "fail": "✗", "skip": "–"}  # a check's verdict in words, not only colour
CREDIT = (
    '<p class="credit">The skeleton and the dance capture it moves by: CMU Graphics Lab '
    'Motion Capture Database, <a href="http://mocap.cs.cmu.edu/">mocap.cs.cmu.edu</a> '
    "(NSF EIA-0196217).</p>"
)


def _html_table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{h}</th>" for h in header)
    body = "".join("<tr>" + "".join(rows_i) + "</tr>" for rows_i in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _wrap(table: str, css: str = "") -> str:
    """A table in a box that scrolls sideways inside the page (never widening it)."""
    if not table.startswith("<table"):  # "none": nothing to box
        return table
    return f'<div class="table-wrap{" " + css if css else ""}">{table}</div>'


def _cell(text: object, css: str = "", title: str = "") -> str:
    attrs = (f' class="{css}"' if css else "") + (f' title="{html.escape(title)}"' if title else "")
    return f"<td{attrs}>{html.escape(str(text))}</td>"


def _candidate_html(result: ResultFile) -> str:
    cands = result.candidates
    if not cands:
        return "<p>no candidates</p>"
    check_names, comp_names = score_columns(cands)
    header = ["rank", "candidate", "seed", "passed", *check_names, "score", *comp_names]
    header += ["BAS music→motion", "BAS motion→music"]
    rows = []
    for c in cands:
        row = [_cell(c.rank), _cell(c.index), _cell(c.seed)]
        row.append(_cell("yes" if c.passed else "no", "pass" if c.passed else "fail"))
        for ch in c.checks:
            css = "skip" if ch.passed is None else ("pass" if ch.passed else "fail")
            value = "skipped" if ch.value is None else f"{MARKS[css]} {ch.value:.4g}"
            row.append(_cell(value, css, f"threshold {ch.threshold}"))
        score = c.score
        row.append(_cell(fmt(None if score is None else score.total)))
        components = {} if score is None else score.components
        row += [_cell(fmt(components.get(n))) for n in comp_names]
        bas = c.beat_alignment
        row += [
            _cell(fmt(None if bas is None else bas.music_to_motion)),
            _cell(fmt(None if bas is None else bas.motion_to_music)),
        ]
        rows.append(row)
    return _html_table([html.escape(h) for h in header], rows)


def _value_text(value: object) -> str:
    if isinstance(value, Mapping):
        return ", ".join(f"{k}={_value_text(v)}" for k, v in value.items())
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _as_stored(record: object) -> dict[str, object]:
    """A record's fields as result.json stores them: a non-finite number as None (null)."""

    def stored(value: object) -> object:
        if isinstance(value, dict):
            return {k: stored(v) for k, v in value.items()}
        return None if isinstance(value, float) and not math.isfinite(value) else value

    return {k: stored(v) for k, v in asdict(record).items()}  # type: ignore[call-overload]


def key_values(doc: Mapping[str, object] | None) -> str:
    """A two-column table of a record's names and values ('none' when empty)."""
    if not doc:
        return "<p>none</p>"
    return _html_table(
        ["name", "value"], [[_cell(k), _cell(_value_text(v))] for k, v in doc.items()]
    )


def _phrases_html(result: ResultFile) -> str:
    """A song's phrases: what each drew, what passed as drawn, whether and how it was refined,
    and how long each took (empty for one phrase)."""
    rows = phrase_rows(result)
    if not rows:
        return ""
    cells = [[_cell(text) for text in row] for row in rows]
    table = _html_table([html.escape(h) for h in PHRASE_HEADER], cells)
    return "<h2>Phrases</h2>" + _wrap(table, "phrases")


def _refinement_html(result: ResultFile) -> str:
    record = result.refinement
    if record is None and result.phrases:
        return "<p>the stitched song was not refined as a whole (see the phrases)</p>"
    return key_values(None if record is None else _as_stored(record))


def render_html(data: ReportData, png: bytes, player: str = "") -> str:
    """A self-contained page: verdict, refinement summary, the player's section (``player``,
    from :func:`cc_motiongen.report.player.player_html`; none when empty), the inlined picture,
    metrics, refinement, a song's phrases, candidates, condition and sampling."""
    result = data.result
    ok = result.selected.passed
    image = base64.b64encode(png).decode("ascii")
    parts = [
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width,initial-scale=1">',
        f"<title>cc-motiongen report</title><style>{STYLE}{PLAYER_CSS if player else ''}</style>"
        "</head><body>",
        "<h1>cc-motiongen generation</h1>",
        f'<p class="status {"pass" if ok else "fail"}">'
        f"{html.escape(result.verdict.message or result.verdict.status)}</p>",
        f'<p class="summary">{html.escape(refinement_summary(result))}</p>',
        _on_beat_html(result),
        player,
        f'<img alt="generation report" src="data:image/png;base64,{image}">',
        "<h2>Metrics</h2>" + _wrap(key_values(_as_stored(result.metrics))),
        "<h2>Refinement</h2>" + _wrap(_refinement_html(result)),
        _phrases_html(result),
        "<h2>Candidates (rank order)</h2>" + _wrap(_candidate_html(result)),
        "<h2>Condition</h2>" + _wrap(key_values(_as_stored(result.condition))),
        "<h2>Sampling</h2>" + _wrap(key_values(result.info.sampling)),
        CREDIT if player else "",
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


def _on_beat_html(result: ResultFile) -> str:
    text = body_beat_summary(result)
    return "" if text is None else f'<p class="summary">{html.escape(text)}</p>'
