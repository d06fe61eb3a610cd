"""``cc-motiongen export OUT --bvh dance.bvh`` and ``cc-motiongen render OUT --mp4 dance.mp4``:
decode a generation folder's returned motion and write it out."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from cc_motiongen.paths import check_output_file
from cc_motiongen.values import frame_rate

if TYPE_CHECKING:  # the CLI imports this module: torch only when a command runs
    from cc_motiongen.render.decode import DecodedMotion

OutArg = Annotated[Path, typer.Argument(help="a generation folder (cc-motiongen generate)")]
FpsOpt = Annotated[
    float | None,
    typer.Option("--fps", callback=frame_rate, help="frame rate, 1-240 (default: the motion's)"),
]


def decode_generation(out: str | Path) -> tuple[DecodedMotion, Path | None]:
    """The decoded ``best.npy`` of a generation folder at its fps, and its music (None when the
    folder was generated from stored features)."""
    from cc_motiongen.output.folder import BEST_NAME, RESULT_NAME, load_generation
    from cc_motiongen.render.checks import check_fps
    from cc_motiongen.render.decode import decode_motion

    out = Path(out)
    data = load_generation(out)
    fps = check_fps(data.result.get("fps"), str(out / RESULT_NAME))
    motion = decode_motion(data.best, fps, source=str(out / BEST_NAME))
    audio = (data.result.get("input") or {}).get("audio")
    return motion, Path(audio) if audio else None


def export_command(
    out: OutArg,
    bvh: Annotated[Path, typer.Option("--bvh", help="the BVH file to write")],
    fps: FpsOpt = None,
) -> None:
    """Decode the returned motion onto the CMU skeleton and write it as BVH."""
    from cc_motiongen.render.bvh_out import write_bvh

    check_output_file(bvh, "--bvh")  # before decoding
    motion, _ = decode_generation(out)
    typer.echo(f"wrote {write_bvh(bvh, motion, fps)}")


def render_command(
    out: OutArg,
    mp4: Annotated[Path, typer.Option("--mp4", help="the MP4 file to write")],
    fps: FpsOpt = None,
) -> None:
    """Decode the returned motion and render it as an MP4 with the music."""
    from cc_motiongen.render.timing import resample_motion
    from cc_motiongen.render.video import write_mp4

    check_output_file(mp4, "--mp4")  # before decoding
    motion, audio = decode_generation(out)
    if fps is not None:
        motion = resample_motion(motion, fps)
    with typer.progressbar(length=motion.frames, label="rendering") as bar:
        write_mp4(mp4, motion, audio, progress=bar.update)
    typer.echo(f"wrote {mp4}")
