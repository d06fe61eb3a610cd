"""The figures of ``evaluation.html``, as PNG bytes.

One set of the evaluation document (evaluation/page.py writes down its contract) gives up to
five figures: (a) raw pass rate against candidates, one line per steps x guidance; (b)
musicality and BAS (music->motion) against steps, one line per guidance, at the largest
candidate count; (c) the quality-latency frontier, seconds per minute of music (log) against
musicality and against FID_k, each cell a labelled point; (d) ablation bars with their 95 %
intervals beside the cell each ablation modifies; (e) histograms of the constraint measures,
generated beside ground truth, with the threshold as a vertical line. Every interval is a
metric's ``low``..``high``; a metric or cell that is absent is left out, never an error.

Drawn on ``matplotlib.figure.Figure`` (the Agg canvas, as report/figure.py draws), no pyplot
state and no display.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Iterable
from typing import Any, TypeGuard

import numpy as np

from cc_motiongen.evaluation.document import CellKey, CellRecord, MeasuresRecord

DPI = 80
PANEL_INCHES = (4.6, 3.2)  # width, height of one panel with its labels and title
MARGIN_INCHES = (0.15, 0.5, 0.45)  # right, bottom (x labels), top (a two-line title) of a panel
TITLE_INCHES = 0.35  # above the panels: the figure's title
BAR_LABEL_INCHES = 1.7  # the ablation names left of the bars
HIST_COLUMNS = 4
HIST_BINS = 30
LOG_SPAN = 100.0  # positive values spanning two decades or more get log-spaced bins
GENERATED_COLOUR, TRUTH_COLOUR, THRESHOLD_COLOUR = "#1565c0", "#ef6c00", "#c62828"
NONE_COLOUR, ABLATION_COLOUR = "#9e9e9e", "#1565c0"
ABLATION_METRICS = (
    "musicality",
    "raw_pass_rate",
    "selected_pass_rate",
    "bas_music_to_motion",
    "fid_k",
    "fid_g",
)
Cell = CellRecord
Point = tuple[float, float, float]  # a metric's value, low, high
Panel = Callable[[Any], None]  # draws one matplotlib Axes


# ------------------------------------------------------------------ reading cells and metrics
def base_key(cell: Cell) -> CellKey:
    """The grid point of a cell: (candidates, steps, guidance)."""
    return cell.key


def cell_label(key: CellKey, ablation: str | None = None) -> str:
    """A short name of a cell, e.g. 'c16 s50 g2.5' or 'c16 s50 g2.5 no-ranking'."""
    label = f"c{key.candidates} s{key.steps} g{_number(key.guidance)}"
    return f"{label} {ablation}" if ablation else label


def _number(value: float) -> str:
    return f"{value:g}"


def interval(cell: Cell, name: str) -> Point | None:
    """(value, low, high) of a cell's metric; None when absent or null (low/high default to it)."""
    metric = cell.metrics.get(name)
    if metric is None or not _is_number(metric.value):
        return None
    value = float(metric.value)
    low = float(metric.low) if _is_number(metric.low) else value
    high = float(metric.high) if _is_number(metric.high) else value
    return value, low, high


def _is_number(value: object) -> TypeGuard[float]:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _points(cells: list[Cell], x_key: str, metric: str) -> list[tuple[Cell, float, Point]]:
    """(cell, x, (value, low, high)) of the cells that have both a number ``x_key`` and the
    metric."""
    found = []
    for cell in cells:
        point, x = interval(cell, metric), getattr(cell, x_key)
        if point is not None and _is_number(x):
            found.append((cell, float(x), point))
    return found


def _errors(points: list[Point]) -> np.ndarray:
    """Asymmetric error bars (2, n) from (value, low, high), never negative."""
    return np.array([[max(v - lo, 0.0), max(hi - v, 0.0)] for v, lo, hi in points]).T.reshape(2, -1)


def grid_cells(cells: list[Cell]) -> list[Cell]:
    """The cells without an ablation."""
    return [c for c in cells if not c.ablation]


# ------------------------------------------------------------------ drawing helpers
def _png(panels: list[tuple[str, Panel]], title: str, columns: int, left: float = 0.8) -> bytes:
    """One figure of titled panels laid out in ``columns``, as PNG bytes. The axes are placed
    by hand (``left`` inches for the y labels): a layout engine would cost most of the time."""
    from matplotlib.figure import Figure

    rows = max(1, math.ceil(len(panels) / columns))
    cols = min(columns, len(panels))
    width, height = PANEL_INCHES[0] * cols, PANEL_INCHES[1] * rows + TITLE_INCHES
    fig = Figure(figsize=(width, height), dpi=DPI)
    right, bottom, top = MARGIN_INCHES
    for i, (name, draw) in enumerate(panels):
        x0 = (i % cols) * PANEL_INCHES[0] + left
        y0 = height - TITLE_INCHES - (i // cols + 1) * PANEL_INCHES[1] + bottom
        box = (x0, y0, PANEL_INCHES[0] - left - right, PANEL_INCHES[1] - bottom - top)
        ax = fig.add_axes((box[0] / width, box[1] / height, box[2] / width, box[3] / height))
        draw(ax)
        ax.set_title(name, loc="left", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=10, x=0.01, y=1 - 0.08 / height, ha="left", va="top")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()


def _log_x(ax: Any, minor: bool) -> None:
    """A log x axis labelled in plain numbers (mathtext powers of ten are slow to lay out);
    ``minor`` ticks labelled where the axis spans less than a decade, else none (each tick
    costs matplotlib milliseconds)."""
    from matplotlib.ticker import LogFormatter, NullLocator

    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(LogFormatter())
    if minor:
        ax.xaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(1, 0.5)))
    else:
        ax.xaxis.set_minor_locator(NullLocator())


def _no_values(ax: Any) -> None:
    ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)


def _errorbar(ax: Any, points: list[tuple[float, Point]], **style: Any) -> None:
    """Points (x, (value, low, high)) with their intervals as error bars."""
    values = [point for _, point in points]
    xs, ys = [x for x, _ in points], [v for v, _, _ in values]
    ax.errorbar(xs, ys, yerr=_errors(values), capsize=3, **style)


def _lines(cells: list[Cell], x_key: str, group: Callable[[Cell], str], metric: str) -> Panel:
    """A panel: ``metric`` against ``x_key``, one line with error bars per group of cells."""

    def draw(ax: Any) -> None:
        groups: dict[str, list[tuple[float, Point]]] = {}
        for cell, x, point in _points(cells, x_key, metric):
            groups.setdefault(group(cell), []).append((x, point))
        if not groups:
            _no_values(ax)
            return
        for label, points in groups.items():  # in the document's order of cells
            _errorbar(ax, sorted(points), label=label, marker="o")
        xs = sorted({x for points in groups.values() for x, _ in points})
        if xs[0] > 0 and len(xs) > 1:
            ax.set_xscale("log", base=2)
        ax.set_xticks(xs, [f"{x:g}" for x in xs])
        ax.set_xlabel(x_key)
        ax.set_ylabel(metric)
        ax.legend(fontsize=7)

    return draw


# ------------------------------------------------------------------ (a), (b), (c)
def _by_steps_guidance(cell: Cell) -> str:
    return f"s{cell.steps} g{_number(cell.guidance)}"


def _by_guidance(cell: Cell) -> str:
    return f"guidance {_number(cell.guidance)}"


def pass_rate_png(cells: list[Cell], set_name: str) -> bytes:
    """(a) Raw pass rate against candidates, one line per steps x guidance."""
    panel = _lines(grid_cells(cells), "candidates", _by_steps_guidance, "raw_pass_rate")
    title = f"{set_name}: raw pass rate against candidates"
    return _png([("raw pass rate (95 % interval)", panel)], title, 1)


def steps_png(cells: list[Cell], set_name: str) -> bytes:
    """(b) Musicality and BAS (music->motion) against steps, one line per guidance, at the
    largest candidate count."""
    grid = grid_cells(cells)
    counts = [c.candidates for c in grid]
    top = max(counts) if counts else None
    chosen = [c for c in grid if c.candidates == top]
    panels = [
        ("musicality", _lines(chosen, "steps", _by_guidance, "musicality")),
        ("BAS music→motion", _lines(chosen, "steps", _by_guidance, "bas_music_to_motion")),
    ]
    return _png(panels, f"{set_name}: against DDIM steps at {top} candidates", 2)


def _frontier(cells: list[Cell], metric: str) -> Panel:
    def draw(ax: Any) -> None:
        shown = [(c, x, p) for c, x, p in _points(cells, "seconds_per_minute", metric) if x > 0]
        if not shown:
            _no_values(ax)
            return
        grid = [(x, p) for c, x, p in shown if not c.ablation]
        ablated = [(x, p) for c, x, p in shown if c.ablation]
        if grid:
            _errorbar(ax, grid, ls="none", marker="o", label="grid")
        if ablated:
            _errorbar(ax, ablated, ls="none", marker="s", mfc="white", label="ablation")
        for cell, x, point in shown:
            label = cell_label(cell.key, cell.ablation)
            ax.annotate(label, (x, point[0]), fontsize=6, xytext=(3, 3), textcoords="offset points")
        _log_x(ax, minor=True)
        ax.margins(x=0.15)  # room for the labels of the rightmost points
        ax.set_xlabel("seconds per minute of music")
        ax.set_ylabel(metric)
        ax.legend(fontsize=7)

    return draw


def frontier_png(cells: list[Cell], set_name: str) -> bytes:
    """(c) The quality-latency frontier: every cell a labelled point, ablations hollow."""
    panels = [
        ("musicality", _frontier(cells, "musicality")),
        ("FID_k (lower is better)", _frontier(cells, "fid_k")),
    ]
    return _png(panels, f"{set_name}: quality against latency", 2)


# ------------------------------------------------------------------ (d) ablations
def ablation_bars(cells: list[Cell]) -> list[tuple[str, Cell]]:
    """(label, cell) of each ablation, preceded by the 'none' cell it modifies (same
    candidates, steps and guidance, ablation null) where the document has one."""
    bases = {base_key(c): c for c in grid_cells(cells)}
    keys = list(dict.fromkeys(base_key(c) for c in cells if c.ablation))
    several = len(keys) > 1
    bars: list[tuple[str, Cell]] = []
    for key in keys:
        prefix = f"{cell_label(key)}: " if several and key in bases else ""
        if key in bases:
            bars.append((f"{prefix}none", bases[key]))
        for cell in cells:
            if cell.ablation and base_key(cell) == key:
                label = cell.ablation if key in bases else cell_label(key, cell.ablation)
                bars.append((f"{prefix}{label}", cell))
    return bars


def _bar_panel(bars: list[tuple[str, Cell]], metric: str) -> Panel:
    def draw(ax: Any) -> None:
        rows = [(label, interval(cell, metric), cell) for label, cell in bars]
        shown = [(label, point, cell) for label, point, cell in rows if point is not None]
        if not shown:
            _no_values(ax)
            return
        ys = np.arange(len(shown))
        points = [point for _, point, _ in shown]
        colours = [ABLATION_COLOUR if cell.ablation else NONE_COLOUR for _, _, cell in shown]
        ax.barh(ys, [v for v, _, _ in points], xerr=_errors(points), color=colours, capsize=3)
        ax.set_yticks(ys, [label for label, _, _ in shown], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel(metric)

    return draw


def ablation_png(cells: list[Cell], set_name: str) -> bytes | None:
    """(d) One bar per ablation and its 'none' cell per metric, with 95 % intervals; None when
    the set has no ablation."""
    bars = ablation_bars(cells)
    if not any(cell.ablation for _, cell in bars):
        return None
    panels = [(metric, _bar_panel(bars, metric)) for metric in ABLATION_METRICS]
    title = f"{set_name}: ablations (grey: the cell they modify)"
    return _png(panels, title, 3, left=BAR_LABEL_INCHES)


# ------------------------------------------------------------------ (e) constraint measures
def finite_values(values: Iterable[float | None] | None) -> tuple[np.ndarray, int]:
    """The finite numbers of a list (None, inf and NaN left out) and how many were left out."""
    raw = list(values or [])
    kept = np.array([float(v) for v in raw if _is_number(v)], dtype=np.float64)
    return kept, len(raw) - kept.size


def histogram_edges(data: np.ndarray, threshold: float | None) -> tuple[np.ndarray, bool]:
    """Bin edges over the data and the threshold; log-spaced (True) where the positive values
    span two decades or more and are most of the data."""
    positive = data[data > 0]
    log = positive.size >= 2 and positive.size * 2 > data.size
    log = log and positive.max() / positive.min() >= LOG_SPAN
    if log:
        ends = [positive.min(), positive.max()]
        ends += [float(threshold)] if _is_number(threshold) and threshold > 0 else []
        return np.geomspace(min(ends), max(ends), HIST_BINS + 1), True
    ends = [data.min(), data.max()] if data.size else [0.0, 1.0]
    ends += [float(threshold)] if _is_number(threshold) else []
    return np.histogram_bin_edges(ends, bins=HIST_BINS, range=(min(ends), max(ends))), False


def _hist(ax: Any, data: np.ndarray, edges: np.ndarray, colour: str, label: str) -> None:
    """The fraction of ``data`` per bin (generated and truth differ in n), when there is any."""
    if data.size:
        weights = np.full(data.size, 1.0 / data.size)
        ax.hist(
            data,
            edges,
            weights=weights,
            histtype="stepfilled",
            color=colour,
            alpha=0.5,
            label=label,
        )


def _measure_panel(
    generated: tuple[float | None, ...],
    truth: tuple[float | None, ...] | None,
    threshold: float | None,
) -> tuple[str, Panel]:
    gen, gen_off = finite_values(generated)
    gt, gt_off = finite_values(truth)
    edges, log = histogram_edges(np.concatenate([gen, gt]), threshold)
    if log:  # zeros and negatives have no place on a log axis: counted as off-scale
        gen_off, gt_off = gen_off + int((gen <= 0).sum()), gt_off + int((gt <= 0).sum())
        gen, gt = gen[gen > 0], gt[gt > 0]
    caption = f"generated n={gen.size}" + (f", truth n={gt.size}" if truth is not None else "")
    off = gen_off + gt_off
    caption += f"; {off} off-scale" if off else ""

    def draw(ax: Any) -> None:
        if not gen.size and not gt.size:
            _no_values(ax)
            return
        _hist(ax, gen, edges, GENERATED_COLOUR, "generated")
        _hist(ax, gt, edges, TRUTH_COLOUR, "truth")
        if _is_number(threshold) and (threshold > 0 or not log):
            ax.axvline(float(threshold), color=THRESHOLD_COLOUR, ls="--", lw=1.2, label="threshold")
        if log:  # two decades or more: the powers of ten are ticks enough
            _log_x(ax, minor=False)
        ax.set_ylabel("fraction")
        ax.legend(fontsize=7)

    return caption, draw


def measures_png(measures: MeasuresRecord | None, set_name: str) -> bytes | None:
    """(e) One histogram per constraint measure; None when the set recorded no measures."""
    if measures is None or not measures.generated:
        return None
    truth = measures.ground_truth  # None for a set without ground truth
    panels = []
    for name, values in measures.generated.items():
        gt = None if truth is None else truth.get(name, ())
        caption, draw = _measure_panel(values, gt, measures.thresholds.get(name))
        panels.append((f"{name}\n{caption}", draw))
    at = f" at {cell_label(measures.cell)}"
    return _png(panels, f"{set_name}: constraint measures{at} (dashed: threshold)", HIST_COLUMNS)
