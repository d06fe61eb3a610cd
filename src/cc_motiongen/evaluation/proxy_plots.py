"""The proxy-validation figure of ``evaluation.html``: each latent proxy against the body.

Three panels from a set's ``proxy_validation`` points (evaluation/proxy.py): musicality
against the decoded body's BAS, the checker's jerk against the body's jitter (one colour per
phrase, since the correlations are taken within a phrase), and the checker's verdict against
the body verdict as a 2 x 2 count. Drawn with evaluation/plots.py's layout.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cc_motiongen.evaluation.document import ProxyPoints, ProxyRecord
from cc_motiongen.evaluation.plots import Panel, _no_values, _png

PALETTE = ("#1565c0", "#ef6c00", "#2e7d32", "#6a1b9a", "#c62828", "#00838f", "#5d4037")


def _series(values: tuple[float | None, ...]) -> list[float]:
    """A stored series as numbers to draw (None, a non-finite value, as NaN: not drawn)."""
    return [np.nan if v is None else v for v in values]


def _scatter(points: tuple[ProxyPoints, ...], x: str, y: str, xlabel: str, ylabel: str) -> Panel:
    def draw(ax: Any) -> None:
        drawn = False
        for k, phrase in enumerate(points):
            xs, ys = _series(getattr(phrase, x)), _series(getattr(phrase, y))
            if xs and len(xs) == len(ys):
                ax.scatter(xs, ys, s=14, color=PALETTE[k % len(PALETTE)], alpha=0.8)
                drawn = True
        if not drawn:
            _no_values(ax)
        ax.set_xlabel(xlabel, fontsize=7)
        ax.set_ylabel(ylabel, fontsize=7)

    return draw


def _verdicts(points: tuple[ProxyPoints, ...]) -> Panel:
    def draw(ax: Any) -> None:
        sanity = [v for p in points for v in p.sanity_pass]
        body = [v for p in points for v in p.body_pass]
        if not sanity or len(sanity) != len(body):
            _no_values(ax)
            return
        counts = np.zeros((2, 2), dtype=int)
        for s, b in zip(sanity, body, strict=True):
            counts[int(b), int(s)] += 1
        ax.imshow(counts, cmap="Blues", origin="lower")
        for (row, col), n in np.ndenumerate(counts):
            ax.text(col, row, str(n), ha="center", va="center", fontsize=10)
        ax.set_xticks([0, 1], ["checker fails", "checker passes"])
        ax.set_yticks([0, 1], ["body fails", "body passes"])

    return draw


def proxy_png(proxy: ProxyRecord | None, set_name: str) -> bytes | None:
    """The figure of a set's proxy validation; None when the set has none."""
    if proxy is None or not proxy.points:
        return None
    points = proxy.points
    panels = [
        ("musicality vs body BAS", _scatter(points, "musicality", "body_bas", "musicality", "BAS")),
        ("jerk vs body jitter", _scatter(points, "jerk", "body_jitter", "jerk p99", "jitter")),
        ("checker vs body verdict", _verdicts(points)),
    ]
    return _png(panels, f"{set_name}: latent proxies against the decoded body", 3)
