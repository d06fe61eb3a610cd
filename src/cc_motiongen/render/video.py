"""The MP4 of a decoded skeleton: a fixed camera, a floor grid, the root's
trail, the bones, and the music muxed in; length equal to the motion.

Frames are drawn with Pillow (a perspective camera looking at the dance's centre from the
front-left, above) and piped as raw RGB into ffmpeg: the ``imageio-ffmpeg`` wheel's binary, else
the system's ``ffmpeg``; neither is a :class:`~cc_motiongen.errors.ConfigError` saying how to get
one. The file is written to a temporary name beside the target and renamed when complete.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from cc_motiongen.errors import ConfigError, DataError
from cc_motiongen.render.decode import DecodedMotion

SIZE = (640, 480)
TRAIL_S = 2.0
PIPE_BYTES = 1 << 20  # the pipe to ffmpeg: one 640x480 RGB frame (900 KiB) fits
BONE_RGB, TRAIL_RGB, GRID_RGB, BACK_RGB = (
    (33, 33, 33),
    (229, 57, 53),
    (200, 200, 200),
    (250, 250, 250),
)


def ffmpeg_binary() -> str:
    """The ffmpeg executable: the imageio-ffmpeg wheel's, else one on PATH."""
    try:
        import imageio_ffmpeg

        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError):
        found = shutil.which("ffmpeg")
    if found is None:
        raise ConfigError(
            "no ffmpeg: install the runtime set (pip install imageio-ffmpeg) or a system ffmpeg",
            key="ffmpeg",
            expected="imageio-ffmpeg wheel or ffmpeg on PATH",
            found="neither",
        )
    return found


class Camera:
    """A pinhole camera on a fixed point, looking at ``target`` (world metres, y up)."""

    def __init__(self, target: np.ndarray, distance: float) -> None:
        eye = target + distance * np.array([0.55, 0.45, 0.7])
        forward = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(forward, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        self.basis = np.stack([right, np.cross(right, forward), forward])
        self.eye = eye
        self.focal = 0.9 * SIZE[1]

    def project(self, points: np.ndarray) -> np.ndarray:
        """``(..., 3)`` world -> ``(..., 2)`` pixels."""
        cam = (points - self.eye) @ self.basis.T
        depth = np.maximum(cam[..., 2], 1e-3)
        return np.stack(
            [
                SIZE[0] / 2 + self.focal * cam[..., 0] / depth,
                SIZE[1] / 2 - self.focal * cam[..., 1] / depth,
            ],
            axis=-1,
        )


def camera_for(motion: DecodedMotion) -> Camera:
    """The fixed camera framing the whole dance."""
    root = motion.root_position
    centre = np.array([root[:, 0].mean(), 0.9, root[:, 2].mean()])
    extent = float(np.ptp(root[:, [0, 2]], axis=0).max())
    return Camera(centre, 2.6 + 1.0 * extent)


def _grid(motion: DecodedMotion, camera: Camera) -> list[tuple[float, float, float, float]]:
    root = motion.root_position
    lo = np.floor(root[:, [0, 2]].min(0)) - 2
    hi = np.ceil(root[:, [0, 2]].max(0)) + 2
    lines = []
    for x in np.arange(lo[0], hi[0] + 0.5, 0.5):
        a, b = camera.project(np.array([[x, 0, lo[1]], [x, 0, hi[1]]]))
        lines.append((a[0], a[1], b[0], b[1]))
    for zz in np.arange(lo[1], hi[1] + 0.5, 0.5):
        a, b = camera.project(np.array([[lo[0], 0, zz], [hi[0], 0, zz]]))
        lines.append((a[0], a[1], b[0], b[1]))
    return lines


def draw_frames(motion: DecodedMotion) -> Callable[[int], bytes]:
    """A function frame index -> raw RGB bytes of that frame."""
    camera = camera_for(motion)
    background = Image.new("RGB", SIZE, BACK_RGB)
    pen = ImageDraw.Draw(background)
    for line in _grid(motion, camera):
        pen.line(line, fill=GRID_RGB, width=1)
    pixels = camera.project(motion.joints)  # (F, J, 2)
    trail = camera.project(motion.root_position * np.array([1.0, 0.0, 1.0]))
    parents = motion.skeleton.parents
    keep = round(TRAIL_S * motion.fps)

    def frame(i: int) -> bytes:
        image = background.copy()
        draw = ImageDraw.Draw(image)
        path = [tuple(p) for p in trail[max(0, i - keep) : i + 1]]
        if len(path) > 1:
            draw.line(path, fill=TRAIL_RGB, width=3)
        for j in range(1, parents.size):
            a, b = pixels[i, parents[j]], pixels[i, j]
            draw.line((a[0], a[1], b[0], b[1]), fill=BONE_RGB, width=4)
        hx, hy = pixels[i, motion.skeleton.names.index("Head")]
        draw.ellipse((hx - 9, hy - 14, hx + 9, hy + 4), outline=BONE_RGB, width=3)
        return image.tobytes()

    return frame


def _widen_pipe(fd: int) -> None:
    """Let the pipe to ffmpeg hold a whole frame (Linux's default holds 64 KiB, a fifteenth of
    one), so each frame is one hand-over instead of fifteen (measured: docs/inference.md). The
    size is a hint: where the system refuses it (another OS, a per-user pipe quota) the pipe
    stays as it is and only the speed differs, never the file."""
    if not sys.platform.startswith("linux"):  # F_SETPIPE_SZ is Linux's
        return
    import fcntl

    try:
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except PermissionError:  # above /proc/sys/fs/pipe-max-size or the user's pipe quota
        return


def write_mp4(
    path: str | Path,
    motion: DecodedMotion,
    audio: str | Path | None,
    *,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Render ``motion`` (at its own fps) with ``audio`` muxed in (cut to the motion's length)."""
    path = Path(path)
    if audio is not None and not Path(audio).is_file():
        raise DataError("the music file is missing", file=audio, expected="an audio file")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.mp4")
    cmd = [
        ffmpeg_binary(),
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{SIZE[0]}x{SIZE[1]}",
        "-r",
        repr(motion.fps),
        "-i",
        "-",
    ]
    if audio is not None:
        cmd += ["-i", str(audio), "-c:a", "aac", "-b:a", "128k"]
    cmd += [
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",  # a stick figure on a flat background: 30 % less encoding time
        "-pix_fmt",
        "yuv420p",
        "-t",
        repr(motion.duration),
        str(tmp),
    ]
    frame = draw_frames(motion)
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None
    _widen_pipe(proc.stdin.fileno())
    try:
        for i in range(motion.frames):
            proc.stdin.write(frame(i))
            if progress is not None:
                progress(1)
        proc.stdin.close()
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        if proc.wait() != 0:
            raise DataError(f"ffmpeg failed: {err.strip()[-500:]}", file=path)
        os.replace(tmp, path)
    finally:
        if proc.poll() is None:
            proc.kill()
        tmp.unlink(missing_ok=True)
    return path
