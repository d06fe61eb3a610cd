"""``cc-motiongen export OUT --bvh dance.bvh`` and ``cc-motiongen render OUT --mp4 dance.mp4``:
decode a generation folder's returned motion (``render.decode.decode_generation``) and write
it out."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cc_motiongen.commands.options import echo
from cc_motiongen.commands.values import frame_rate
from cc_motiongen.paths import check_output_file

OutArg = Annotated[Path, typer.Argument(help="a generation folder (cc-motiongen generate)")]
FpsOpt = Annotated[
    float | None,
    typer.Option("--fps", callback=frame_rate, help="frame rate, 1-240 (default: the motion's)"),
]


def export_command(
    out: OutArg,
    bvh: Annotated[Path, typer.Option("--bvh", help="the BVH file to write")],
    fps: FpsOpt = None,
) -> None:
    """Decode the returned motion onto the CMU skeleton and write it as BVH."""
    from cc_motiongen.render.bvh_out import write_bvh
    from cc_motiongen.render.decode import decode_generation

    check_output_file(bvh, "--bvh")  # before decoding
    motion, _ = decode_generation(out)
    echo(f"wrote {write_bvh(bvh, motion, fps)}")


def render_command(
    out: OutArg,
    mp4: Annotated[Path, typer.Option("--mp4", help="the MP4 file to write")],
    fps: FpsOpt = None,
) -> None:
    """Decode the returned motion and render it as an MP4 with the music."""
    from cc_motiongen.render.decode import decode_generation
    from cc_motiongen.render.timing import resample_motion
    from cc_motiongen.render.video import write_mp4

    check_output_file(mp4, "--mp4")  # before decoding
    motion, audio = decode_generation(out)
    if fps is not None:
        motion = resample_motion(motion, fps)
    with typer.progressbar(length=motion.frames, label="rendering") as bar:
        write_mp4(mp4, motion, audio, progress=bar.update)
    echo(f"wrote {mp4}")
