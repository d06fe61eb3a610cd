"""The evaluation page, ``evaluation.html``, of ``cc-motiongen evaluate``.

Rendered from the evaluation document (``evaluation.document.EvaluationDoc``, the records
``evaluation.json`` is written from and read back into). Self-contained: the
figures (evaluation/plots.py) inlined as base64 PNG, the style of report/page.py, no script and
no network URL. A header names model, device, command and time; then one section per set
(its source, n_phrases, figures, every cell with every metric as ``value [low, high] (n)``,
the ground-truth row, the skipped files with reasons). A null value reads "–"; a metric, cell,
ablation or ground truth that is absent is left out, never an error.

The document as JSON holds it::

    {"schema_version": 1, "model": "<path>", "device": "<cpu model / gpu and capabilities>",
     "created": "<iso time>", "command": "<the command line>",
     "grid": {"candidates": [1, 4, 16], "steps": [10, 20, 50], "guidance": [0.0, 2.5]},
     "ablations": ["no-ranking", ...], "seeds": [0],
     "bas": {"sigma_s": 0.1, "fps": 30.0},
     "reference": {"description": "...", "n_phrases": 40},
     "sets": {"<set name: 'data' | 'audio_dir'>": {
         "source": "<folder>", "n_phrases": 12, "music_s": 96.0, "has_ground_truth": true,
         "skipped": [{"file": "...", "reason": "..."}],
         "ground_truth": {"<metric>": METRIC, ...} | null,
         "proxy_validation": {"musicality_vs_body_bas": METRIC, "jerk_vs_body_jitter": METRIC,
                              "sanity_vs_body": METRIC, "candidates": int,
                              "body_bounds": {"<measure>": float},
                              "points": [{"musicality": [float], "body_bas": [float],
                                          "jerk": [float], "body_jitter": [float],
                                          "sanity_pass": [bool], "body_pass": [bool]}]} | null,
         "measures": {"thresholds": {"<check>": float},
                      "cell": {"candidates": 16, "steps": 50, "guidance": 2.5},
                      "generated": {"<check>": [float | null]},
                      "ground_truth": {"<check>": [float | null]} | null},
         "cells": [{"candidates": 16, "steps": 50, "guidance": 2.5,
                    "ablation": null | "no-ranking" | "no-sanity" | "thresholds-x0.75"
                                | "thresholds-x1.5" | "no-refinement" | "guidance-0"
                                | "model:<name>",
                    "wall_s": float, "seconds_per_minute": float,
                    "metrics": {"<metric>": METRIC, ...}}, ...]}}}

    METRIC = {"value": float | null, "low": float | null, "high": float | null, "n": int}

Metric names: ``raw_pass_rate``, ``selected_pass_rate``, ``refined_fraction``, ``musicality``,
``musicality_single``, ``musicality_unconditional``, ``musicality_mismatched``,
``bas_music_to_motion``, ``bas_motion_to_music``, ``fid_k``, ``fid_g``, ``div_k``, ``div_g``,
``div_k_candidates``, the body's (``bas_body_*``, ``kinematic_beats_per_s``, ``pfc``,
``foot_skate_ratio``, ``fid_k_body``/``kid_k_body``, ``fid_g_body``/``kid_g_body``), and
dotted ones (``raw_pass_rate.<check>``, ``musicality.<component>``), each family tabled apart.
An ablation cell is compared with the cell of the same candidates, steps and guidance whose
ablation is null. Measures are keyed by sanity check name.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from cc_motiongen.atomic import write_atomic
from cc_motiongen.evaluation import plots
from cc_motiongen.evaluation.body import BODY_PHRASE_KEYS, BODY_SET_KEYS
from cc_motiongen.evaluation.document import CellRecord, EvaluationDoc, Metric, SetRecord
from cc_motiongen.evaluation.proxy_plots import proxy_png
from cc_motiongen.report.page import STYLE, _cell, _html_table, key_values
from cc_motiongen.report.summary import fmt

BODY_METRICS = (*BODY_PHRASE_KEYS, *BODY_SET_KEYS)
MAIN_METRICS = (
    "raw_pass_rate",
    "selected_pass_rate",
    "refined_fraction",
    "musicality",
    "musicality_single",
    "musicality_unconditional",
    "musicality_mismatched",
    "bas_music_to_motion",
    "bas_motion_to_music",
    "fid_k",
    "fid_g",
    "div_k",
    "div_g",
    "div_k_candidates",
    "root_speed_ratio",
    "turn_rate_ratio",
    *BODY_METRICS,
)
PROXY_KEYS = ("musicality_vs_body_bas", "jerk_vs_body_jitter", "sanity_vs_body")
HEADER_KEYS = (
    "model",
    "device",
    "command",
    "created",
    "schema_version",
    "grid",
    "ablations",
    "seeds",
    "bas",
    "reference",
    "body_reference",
)
CELL_COLUMNS = ("candidates", "steps", "guidance", "ablation", "wall_s", "seconds_per_minute")
EXTRA_STYLE = "td.name,th.name{text-align:left} figure{margin:1em 0} nav a{margin-right:1em}"


def interval_text(metric: Metric | None) -> str:
    """``value [low, high] (n)`` in three decimals; '–' for a null or absent value."""
    if metric is None or metric.value is None:
        return "–"
    return f"{fmt(metric.value)} [{fmt(metric.low)}, {fmt(metric.high)}] ({metric.n})"


def metric_families(names: list[str]) -> list[tuple[str, list[str]]]:
    """The metric names in tables: the main ones in contract order (then any other undotted
    name), then one family per dotted prefix ('raw_pass_rate.*', 'musicality.*', ...)."""
    undotted = [n for n in MAIN_METRICS if n in names]
    undotted += sorted(n for n in names if "." not in n and n not in MAIN_METRICS)
    families: dict[str, list[str]] = {}
    for name in names:
        if "." in name:
            families.setdefault(name.split(".", 1)[0], []).append(name)
    tables = [("metrics", undotted)] if undotted else []
    return tables + [(f"{prefix}.*", sorted(members)) for prefix, members in families.items()]


def _metric_names(cells: tuple[CellRecord, ...]) -> list[str]:
    names: dict[str, None] = {}
    for cell in cells:
        names.update(dict.fromkeys(cell.metrics))
    return list(names)


def _column_text(cell: CellRecord, column: str) -> str:
    value = getattr(cell, column)
    if column == "ablation":
        return "none" if value is None else str(value)
    return fmt(value) if column in ("wall_s", "seconds_per_minute") else str(value)


def _cell_tables(cells: tuple[CellRecord, ...]) -> str:
    """Every cell with every metric, one table per family of metrics."""
    if not cells:
        return "<p>no cells</p>"
    parts = []
    for family, names in metric_families(_metric_names(cells)) or [("metrics", [])]:
        header = [html.escape(c) for c in CELL_COLUMNS] + [html.escape(n) for n in names]
        rows = []
        for cell in cells:
            row = [_cell(_column_text(cell, column)) for column in CELL_COLUMNS]
            rows.append(row + [_cell(interval_text(cell.metrics.get(n))) for n in names])
        parts.append(f"<h4>{html.escape(family)}</h4>" + _html_table(header, rows))
    return "\n".join(parts)


def _ground_truth_html(record: SetRecord) -> str:
    truth = record.ground_truth
    if not truth:
        return "<p>no ground truth in this set; FID is measured against the reference set</p>"
    names = [n for _, family in metric_families(list(truth)) for n in family]
    rows = [[_cell(interval_text(truth[n])) for n in names]]
    return _html_table([html.escape(n) for n in names], rows)


def _proxy_html(record: SetRecord) -> str:
    proxy = record.proxy_validation
    if proxy is None:
        return "<p>no proxy validation (the body was not decoded)</p>"
    header = ["proxy", "value [low, high] (n)"]
    rows = [[_cell(k, "name"), _cell(interval_text(proxy.estimates.get(k)))] for k in PROXY_KEYS]
    bounds = proxy.body_bounds
    return _html_table(header, rows) + key_values({f"bound {k}": v for k, v in bounds.items()})


def _skipped_html(record: SetRecord) -> str:
    skipped = record.skipped
    if not skipped:
        return "<p>no file skipped</p>"
    rows = [[_cell(s.file, "name"), _cell(s.reason, "name")] for s in skipped]
    return f"<p>{len(rows)} skipped</p>" + _html_table(["file", "reason"], rows)


def set_figures(name: str, record: SetRecord) -> list[tuple[str, bytes]]:
    """(caption, PNG) of a set's figures: the grid's three where it has cells without an
    ablation, the ablation bars where it has ablations, the histograms where it has measures."""
    cells = list(record.cells)
    figures: list[tuple[str, bytes | None]] = []
    if plots.grid_cells(cells):
        figures += [
            ("raw pass rate against candidates", plots.pass_rate_png(cells, name)),
            ("musicality and BAS against steps", plots.steps_png(cells, name)),
            ("quality-latency frontier", plots.frontier_png(cells, name)),
        ]
    figures.append(("ablations", plots.ablation_png(cells, name)))
    figures.append(("constraint measures", plots.measures_png(record.measures, name)))
    proxy = record.proxy_validation
    figures.append(("latent proxies against the body", proxy_png(proxy, name)))
    return [(caption, png) for caption, png in figures if png is not None]


def _figure_html(set_name: str, caption: str, png: bytes) -> str:
    alt = html.escape(f"{set_name}: {caption}")
    image = base64.b64encode(png).decode("ascii")
    return f'<figure><img alt="{alt}" src="data:image/png;base64,{image}"></figure>'


def _anchor(name: str) -> str:
    return "set-" + "".join(ch if ch.isalnum() else "-" for ch in name)


def _set_html(name: str, record: SetRecord) -> str:
    about: dict[str, object] = {
        "source": record.source,
        "n_phrases": record.n_phrases,
        "music_s": record.music_s,
        "has_ground_truth": record.has_ground_truth,
        "cells": len(record.cells),
    }
    parts = [
        f'<section id="{_anchor(name)}"><h2>Set {html.escape(name)}</h2>',
        f"<p>{record.n_phrases} phrases from {html.escape(record.source)}</p>",
        key_values(about),
        *(_figure_html(name, caption, png) for caption, png in set_figures(name, record)),
        "<h3>Cells</h3>",
        _cell_tables(record.cells),
        "<h3>Ground truth</h3>",
        _ground_truth_html(record),
        "<h3>Proxy validation</h3>",
        _proxy_html(record),
        "<h3>Skipped files</h3>",
        _skipped_html(record),
        "</section>",
    ]
    return "\n".join(parts)


def _plain(value: object) -> object:
    """A list of the header as comma-separated words."""
    return ", ".join(map(str, value)) if isinstance(value, list) else value


def _header_html(doc: EvaluationDoc) -> str:
    stored = doc.header()
    header = {key: _plain(stored[key]) for key in HEADER_KEYS}
    links = " ".join(f'<a href="#{_anchor(n)}">{html.escape(n)}</a>' for n in doc.sets)
    return (
        "<h1>cc-motiongen evaluation</h1>"
        f"<p>{html.escape(doc.model)} on "
        f"{html.escape(doc.device)}, {html.escape(doc.created)}"
        f"</p>{key_values(header)}<nav>sets: {links}</nav>"
    )


def render_evaluation_html(doc: EvaluationDoc) -> str:
    """The self-contained evaluation page of an evaluation document (contract above)."""
    parts = [
        '<!doctype html><html lang="en"><head><meta charset="utf-8">',
        f"<title>cc-motiongen evaluation</title><style>{STYLE}{EXTRA_STYLE}</style></head><body>",
        _header_html(doc),
        *(_set_html(name, record) for name, record in doc.sets.items()),
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


def write_evaluation_html(doc: EvaluationDoc, path: str | Path) -> Path:
    """Render the document and write it to ``path`` atomically; returns the path."""
    return write_atomic(path, render_evaluation_html(doc).encode("utf-8"))
