"""(Re-)render ``report.png`` and ``report.html`` of a generation folder from its files, so
``cc-motiongen report OUT`` redraws both at any time."""

from __future__ import annotations

from pathlib import Path

from cc_motiongen.output.folder import HTML_NAME, PNG_NAME, load_generation
from cc_motiongen.report.figure import render_png
from cc_motiongen.report.page import render_html


def render_report(out: str | Path) -> tuple[Path, Path]:
    """Write ``report.png`` and ``report.html`` into the generation folder ``out``."""
    out = Path(out)
    data = load_generation(out)
    png = render_png(data)
    (out / PNG_NAME).write_bytes(png)
    (out / HTML_NAME).write_text(render_html(data, png), encoding="utf-8")
    return out / PNG_NAME, out / HTML_NAME
