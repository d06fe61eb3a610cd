"""(Re-)render ``report.png`` and ``report.html`` of a generation folder from its files, so
``cc-motiongen report OUT`` redraws both at any time. The page's dance player decodes the
returned motion (and a few stored candidates), unless the caller passes the decoding it already
has (the demo: the one of ``dance.bvh``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cc_motiongen.commands.options import echo

if TYPE_CHECKING:
    from cc_motiongen.render.decode import DecodedMotion


def report_command(
    out: Annotated[Path, typer.Argument(help="A folder written by `cc-motiongen generate`.")],
) -> None:
    """Re-render report.png and report.html of a generation folder from its files."""
    png, html_page = render_report(out)
    echo(f"wrote {png} and {html_page}")


def render_report(out: str | Path, *, decoded: DecodedMotion | None = None) -> tuple[Path, Path]:
    """Write ``report.png`` and ``report.html`` into the generation folder ``out``;
    ``decoded``: the returned motion already decoded (else decoded here)."""
    from cc_motiongen.atomic import write_atomic
    from cc_motiongen.output.folder import HTML_NAME, PNG_NAME, load_generation
    from cc_motiongen.report.figure import render_png
    from cc_motiongen.report.page import render_html
    from cc_motiongen.report.player import player_html, player_parts

    out = Path(out)
    data = load_generation(out)
    png = render_png(data)
    player = player_html(player_parts(out, data, decoded), data)
    write_atomic(out / PNG_NAME, png)
    write_atomic(out / HTML_NAME, render_html(data, png, player).encode("utf-8"))
    return out / PNG_NAME, out / HTML_NAME
