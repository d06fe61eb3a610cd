"""The report picture of a generation, ``report.png``.

One picture a person would rather look at than read: the audio's RMS and onset strength with
beat and bar lines, above the best candidate's momentum and speed with its accents (momentum
dips) and kinematic beats (speed minima) marked on the same time axis; the root path seen from
above; where the time went (and, for a song, how many phrases were refined); and a table of
every candidate with pass/fail per check and its score components. Drawn from the files of a
generation folder (output/folder.py) only.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from pydantic import ValidationError

from cc_motiongen.config import MusicalityConfig
from cc_motiongen.output.folder import ReportData
from cc_motiongen.report.summary import fmt, headline, raw_passed, refinement_summary, score_columns
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.beats import kinematic_beats, momentum_accents
from cc_motiongen.validation.musicality import DEFAULT_BEAT_PERIOD_S, accent_half_window

MAX_TABLE_ROWS = 24  # rows drawn in the PNG; the HTML lists every candidate
HEADER_ROWS = 2  # the table header is two text lines high
ROW_INCHES = 0.24
DPI = 110
PASS_COLOUR, FAIL_COLOUR, SKIP_COLOUR = "#c8e6c9", "#ffcdd2", "#eeeeee"
ABBREVIATIONS = {
    "quaternion": "quat",
    "percentile": "pct",
    "continuity": "cont",
    "monotonic": "mono",
    "velocity": "vel",
    "acceleration": "acc",
    "coherence": "coh",
    "alignment": "align",
    "momentum": "mom",
}


def _short(name: str) -> str:
    """A column header: words abbreviated, one per line."""
    return "\n".join(ABBREVIATIONS.get(word, word) for word in name.split("_"))


def _unit(x: np.ndarray) -> np.ndarray:
    """Scale to [0, 1] for drawing (a constant series is drawn at 0)."""
    x = np.asarray(x, dtype=np.float64)
    span = float(np.ptp(x)) if x.size else 0.0
    return (x - x.min()) / span if span > 0 else np.zeros_like(x)


def _beat_lines(ax: Any, data: ReportData) -> None:
    """Beat and bar lines across the axes' height: one artist each (a song has hundreds)."""
    spans = {"ymin": 0.0, "ymax": 1.0, "transform": ax.get_xaxis_transform(), "zorder": 0}
    ax.vlines(np.asarray(data.arrays["beat_times"]), color="#9e9e9e", lw=0.6, ls=":", **spans)
    ax.vlines(np.asarray(data.arrays["bar_times"]), color="#424242", lw=1.2, alpha=0.6, **spans)


def _plot_audio(ax: Any, data: ReportData) -> None:
    fps = float(data.arrays["audio_fps"])
    rms, onset = data.arrays["rms"], data.arrays["onset_strength"]
    t = np.arange(rms.shape[0]) / fps
    ax.fill_between(t, 0, _unit(rms), color="#90caf9", alpha=0.7, label="RMS")
    ax.plot(t, _unit(onset), color="#e65100", lw=0.9, label="onset strength")
    _beat_lines(ax, data)
    ax.set_ylabel("audio (scaled)")
    ax.set_title("Audio energy and onsets; dotted: beats, solid: bars", loc="left", fontsize=10)
    ax.legend(loc="upper right", fontsize=8, ncol=2)


def _accents(data: ReportData, momentum: np.ndarray) -> np.ndarray:
    """Frames of the motion accents, found as the musicality scorer finds them."""
    try:
        config = MusicalityConfig(**data.result.get("musicality", {}))
    except ValidationError:  # a result.json from another version: the defaults
        config = MusicalityConfig()
    tempo = data.result.get("condition", {}).get("tempo")
    beats = np.asarray(data.arrays["beat_times"])
    if tempo:
        period = 60.0 / float(tempo)
    else:
        period = float(np.median(np.diff(beats))) if beats.size > 1 else DEFAULT_BEAT_PERIOD_S
    half = accent_half_window(config.accent_window, period, data.fps)
    return np.flatnonzero(momentum_accents(momentum[None], half, config.accent_prominence)[0])


def _plot_motion(ax: Any, data: ReportData) -> None:
    best, fps = data.best.astype(np.float64), data.fps
    t = np.arange(best.shape[0]) / fps
    momentum = best[:, MotionDim.MOMENTUM]
    speed = np.linalg.norm(best[:, MotionDim.VELOCITY], axis=1)
    ax.plot(t, momentum, color="#6a1b9a", lw=1.2, label="momentum")
    dips = _accents(data, momentum)
    ax.plot(t[dips], momentum[dips], "^", color="#6a1b9a", ms=7, label="accents")
    ax.set_ylabel("momentum")
    twin = ax.twinx()
    twin.plot(t, speed, color="#2e7d32", lw=1.0, alpha=0.8, label="speed")
    kin = kinematic_beats(best, fps) if np.isfinite(best).all() else np.zeros(0)
    idx = np.clip(np.round(kin * fps).astype(np.int64), 0, best.shape[0] - 1)
    twin.plot(kin, speed[idx], "x", color="#2e7d32", ms=6, label="kinematic beats")
    twin.set_ylabel("speed")
    _beat_lines(ax, data)
    ax.set_title(_motion_title(data.result), loc="left", fontsize=10)
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper right", fontsize=8, ncol=4)
    ax.set_xlabel("time (s)")


def _motion_title(result: dict[str, Any]) -> str:
    selected = result["selected"]
    verdict = "passed" if selected["passed"] else "FAILED the sanity checks"
    if result.get("phrases"):
        return f"Returned motion: the song's {len(result['phrases'])} phrases stitched ({verdict})"
    return f"Best candidate #{selected['index']} (seed {selected['seed']}, {verdict})"


def _plot_path(ax: Any, best: np.ndarray) -> None:
    pos = best[:, MotionDim.POSITION].astype(np.float64)
    ax.plot(pos[:, 0], pos[:, 2], color="#bdbdbd", lw=0.8, zorder=1)
    points = ax.scatter(pos[:, 0], pos[:, 2], c=np.arange(len(pos)), cmap="viridis", s=6, zorder=2)
    ax.plot(pos[0, 0], pos[0, 2], "o", color="#1b5e20", ms=8, label="start")
    ax.plot(pos[-1, 0], pos[-1, 2], "s", color="#b71c1c", ms=8, label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x")
    ax.set_ylabel("z")
    ax.set_title("Root path from above (colour: frame)", loc="left", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.figure.colorbar(points, ax=ax, fraction=0.046, pad=0.02)


def _plot_timing(ax: Any, result: dict[str, Any]) -> None:
    m = result["metrics"]
    parts = {k: float(m[f"{k}_time_s"] or 0.0) for k in ("diffusion", "validation", "refinement")}
    parts["other"] = max(float(m["total_time_s"] or 0.0) - sum(parts.values()), 0.0)
    colours = ["#1565c0", "#ef6c00", "#6a1b9a", "#9e9e9e"]
    left = 0.0
    for (name, value), colour in zip(parts.items(), colours, strict=True):
        ax.barh([0], [value], left=left, color=colour, label=f"{name} {value:.2f} s")
        left += value
    ax.set_yticks([])
    ax.set_xlabel("seconds")
    ax.set_ylim(-0.6, 1.4)
    ax.legend(fontsize=8, loc="upper left", ncol=4, frameon=False)
    ax.set_title(
        f"{m['num_samples']} candidates, {raw_passed(m)} passed as drawn "
        f"({m['sanity_pass_rate']:.0%}), best score {fmt(m['best_score'])}, total "
        f"{float(m['total_time_s'] or 0.0):.2f} s\n{refinement_summary(result)}",
        loc="left",
        fontsize=9,
        wrap=True,
    )


def _table_rows(result: dict[str, Any]) -> tuple[list[str], list[list[str]], list[list[str]]]:
    """Header, cell texts and cell colours of the candidate table."""
    cands = result["candidates"]
    check_names, comp_names = score_columns(cands)
    header = ["rank", "cand", "seed", "pass", *map(_short, check_names), "score"]
    header += [*map(_short, comp_names), "BAS\nmus→mot", "BAS\nmot→mus"]
    texts, colours = [], []
    for c in cands:
        ok = PASS_COLOUR if c["passed"] else FAIL_COLOUR
        row = [str(c["rank"]), str(c["index"]), str(c["seed"]), "✓" if c["passed"] else "✗"]
        colour = ["white", "white", "white", ok]
        for check in c["checks"]:
            passed = check["passed"]
            row.append("–" if passed is None else ("✓" if passed else "✗"))
            colour.append(
                SKIP_COLOUR if passed is None else (PASS_COLOUR if passed else FAIL_COLOUR)
            )
        score = c["score"] or {}
        row.append(fmt(score.get("total")))
        row += [fmt(score.get("components", {}).get(name)) for name in comp_names]
        bas = c["beat_alignment"] or {}
        row += [fmt(bas.get("music_to_motion")), fmt(bas.get("motion_to_music"))]
        colour += ["white"] * (len(row) - len(colour))
        texts.append(row)
        colours.append(colour)
    return header, texts, colours


def _plot_table(ax: Any, result: dict[str, Any]) -> None:
    header, texts, colours = _table_rows(result)
    ax.axis("off")
    if not texts:
        return
    shown = texts[:MAX_TABLE_ROWS]
    table = ax.table(
        cellText=shown,
        cellColours=colours[:MAX_TABLE_ROWS],
        colLabels=header,
        loc="upper center",
        cellLoc="center",
    )
    table.auto_set_font_size(False)
    table.set_fontsize(7.5)
    row_height = 1.0 / (len(shown) + HEADER_ROWS)  # the header row is two rows high
    for (row, _col), cell in table.get_celld().items():
        cell.set_height(row_height * (HEADER_ROWS if row == 0 else 1))
    hidden = len(texts) - len(shown)
    more = f" ({hidden} more in report.html)" if hidden > 0 else ""
    title = f"Candidates in rank order{more}"
    if result.get("phrases"):
        title = "The stitched song, checked and scored as one (its phrases: report.html)"
    ax.set_title(title, loc="left", fontsize=10)


def render_png(data: ReportData) -> bytes:
    """The report picture as PNG bytes (matplotlib's Agg canvas, no pyplot, no display)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = min(len(data.result["candidates"]), MAX_TABLE_ROWS)
    table_h = ROW_INCHES * (rows + HEADER_ROWS) + 0.4
    heights = [2.3, 2.6, 3.4, table_h]
    fig = Figure(figsize=(15, sum(heights) + 0.8), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(4, 2, height_ratios=heights, width_ratios=[1.2, 1])
    audio = fig.add_subplot(grid[0, :])
    _plot_audio(audio, data)
    _plot_motion(fig.add_subplot(grid[1, :], sharex=audio), data)
    _plot_path(fig.add_subplot(grid[2, 0]), data.best)
    _plot_timing(fig.add_subplot(grid[2, 1]), data.result)
    _plot_table(fig.add_subplot(grid[3, :]), data.result)
    fig.suptitle(headline(data.result), fontsize=12, x=0.01, ha="left")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()
