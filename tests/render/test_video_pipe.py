"""The pipe to ffmpeg (render/video.py): a whole frame fits in it, so a frame is one hand-over."""

from __future__ import annotations

import os
import sys

from cc_motiongen.render.video import PIPE_BYTES, SIZE, _widen_pipe


def test_the_pipe_holds_a_whole_frame() -> None:
    assert SIZE[0] * SIZE[1] * 3 <= PIPE_BYTES  # one raw RGB frame
    read, write = os.pipe()
    try:
        _widen_pipe(write)
        if sys.platform.startswith("linux"):
            import fcntl

            assert fcntl.fcntl(write, fcntl.F_GETPIPE_SZ) >= PIPE_BYTES
            os.write(write, b"x" * (SIZE[0] * SIZE[1] * 3))  # would block on a 64 KiB pipe
            assert len(os.read(read, PIPE_BYTES)) == SIZE[0] * SIZE[1] * 3
    finally:
        os.close(read)
        os.close(write)
