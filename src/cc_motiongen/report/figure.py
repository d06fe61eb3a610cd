"""The report picture of a generation, ``report.png``.

One picture a person would rather look at than read: the audio's RMS and onset strength with
beat and bar lines, above the best candidate's momentum and speed with its accents (momentum
dips) and kinematic beats (speed minima) marked on the same time axis; the root path seen from
above; where the time went (and, for a song, how many phrases were refined). The table of every
candidate (pass/fail per check with its value and threshold, the score's components) is text in
``report.html``, not drawn here: laying out its hundreds of cells was most of the picture's
time. Drawn from the files of a generation folder (output/folder.py) only.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from pydantic import ValidationError

from cc_motiongen.config import MusicalityConfig
from cc_motiongen.output.folder import ReportData
from cc_motiongen.output.record import ResultFile
from cc_motiongen.report.summary import fmt, headline, refinement_summary, seconds
from cc_motiongen.types import MotionDim
from cc_motiongen.validation.beats import kinematic_beats, momentum_accents
from cc_motiongen.validation.musicality import DEFAULT_BEAT_PERIOD_S, accent_half_window

DPI = 100
WIDTH_INCHES = 15.0
PANEL_INCHES = (2.3, 2.6, 3.4)  # audio, motion, root path beside the timing
MARGIN_INCHES = {"left": 0.75, "right": 0.75, "top": 0.8, "bottom": 0.55}  # room for the labels
GAP_INCHES = {"h": 1.0, "w": 0.12}  # between rows (inches), between the bottom two (fraction)
HEADLINE_CHARACTERS = 170  # a longer headline breaks after a sentence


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
        config = MusicalityConfig.model_validate(dict(data.result.info.musicality or {}))
    except ValidationError:  # a result.json from another version: the defaults
        config = MusicalityConfig()
    tempo = data.result.condition.tempo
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


def _motion_title(result: ResultFile) -> str:
    selected = result.selected
    verdict = "passed" if selected.passed else "FAILED the sanity checks"
    if result.phrases:
        return f"Returned motion: the song's {len(result.phrases)} phrases stitched ({verdict})"
    return f"Best candidate #{selected.index} (seed {selected.seed}, {verdict})"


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


def _plot_timing(ax: Any, result: ResultFile) -> None:
    m = result.metrics
    parts = {
        "diffusion": seconds(m.diffusion_time_s),
        "validation": seconds(m.validation_time_s),
        "refinement": seconds(m.refinement_time_s),
    }
    parts["other"] = max(seconds(m.total_time_s) - sum(parts.values()), 0.0)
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
        f"{m.num_samples} candidates, {m.raw_passed} passed as drawn "
        f"({m.sanity_pass_rate:.0%}), best score {fmt(m.best_score)}, total "
        f"{seconds(m.total_time_s):.2f} s\n{refinement_summary(result)}\n"
        "every candidate's checks and scores: report.html, Candidates",
        loc="left",
        fontsize=9,
    )


def _lines(text: str) -> str:
    """``text`` broken after its sentences into lines of at most :data:`HEADLINE_CHARACTERS`
    (where a sentence allows), as the fixed grid has no layout engine to wrap it."""
    lines = [""]
    for sentence in text.split(". "):
        joined = f"{lines[-1]}. {sentence}" if lines[-1] else sentence
        if len(joined) > HEADLINE_CHARACTERS and lines[-1]:
            lines[-1] += "."
            lines.append(sentence)
        else:
            lines[-1] = joined
    return "\n".join(lines)


def render_png(data: ReportData) -> bytes:
    """The report picture as PNG bytes (matplotlib's Agg canvas, no pyplot, no display), drawn
    once on a fixed grid: no layout engine, whose measuring pass lays out every text twice."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    width, height = WIDTH_INCHES, sum(PANEL_INCHES) + MARGIN_INCHES["top"] + MARGIN_INCHES["bottom"]
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(
        len(PANEL_INCHES),
        2,
        height_ratios=PANEL_INCHES,
        width_ratios=[1.2, 1],
        left=MARGIN_INCHES["left"] / width,
        right=1 - MARGIN_INCHES["right"] / width,
        top=1 - MARGIN_INCHES["top"] / height,
        bottom=MARGIN_INCHES["bottom"] / height,
        hspace=GAP_INCHES["h"] * len(PANEL_INCHES) / sum(PANEL_INCHES),
        wspace=GAP_INCHES["w"],
    )
    audio = fig.add_subplot(grid[0, :])
    _plot_audio(audio, data)
    _plot_motion(fig.add_subplot(grid[1, :], sharex=audio), data)
    _plot_path(fig.add_subplot(grid[2, 0]), data.best)
    _plot_timing(fig.add_subplot(grid[2, 1]), data.result)
    fig.suptitle(_lines(headline(data.result)), fontsize=12, x=0.01, y=0.99, ha="left", va="top")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()
