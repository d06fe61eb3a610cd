"""``generate --bvh [PATH] --mp4 [PATH]`` writes the files ``export`` and ``render`` write on the
same folder (the BVH byte for byte, the MP4's streams as long), from one decoding that the
report's player shows too. Real subprocesses, the bundled model, a synthesised song."""

from __future__ import annotations

import base64
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from cc_motiongen.data.bvh import parse_bvh
from cc_motiongen.data.synthetic import synth_music

SONG_SECONDS = 6.0
FAST = ("--steps", "3", "--candidates", "2", "--no-refine", "--seed", "5")


def cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    done = subprocess.run(
        [sys.executable, "-m", "cc_motiongen", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return done


def stream_seconds(mp4: Path, stream: str) -> float:
    """The duration of the MP4's first video (``v``) or audio (``a``) stream, decoded."""
    import imageio_ffmpeg

    done = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-nostats", "-i", str(mp4),
         "-map", f"0:{stream}:0", "-f", "null", "-", "-progress", "pipe:1"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    times = re.findall(r"out_time_us=(\d+)", done.stdout)
    assert times, done.stderr
    return int(times[-1]) / 1e6


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("views")
    song = root / "song.wav"
    sf.write(song, synth_music(11, 112.0, SONG_SECONDS, 22050)[0], 22050)
    bare, named = root / "bare", root / "named"
    done = cli("generate", "--audio", song, "--out", bare, "--bvh", "--mp4", *FAST)
    assert f"wrote {bare / 'dance.bvh'}" in done.stdout
    cli("generate", "--audio", song, "--out", named, *FAST,
        "--bvh", root / "mine.bvh", "--mp4", root / "mine.mp4")  # fmt: skip
    inside = root / "inside"  # not there yet: generate makes it
    done = cli("generate", "--audio", song, "--out", inside, "--bvh", inside / "mine.bvh", *FAST)
    assert done.returncode == 0, done.stderr[-2000:]
    cli("export", bare, "--bvh", root / "export.bvh")
    cli("render", bare, "--mp4", root / "render.mp4")
    return {"root": root, "bare": bare, "named": named, "inside": inside}


def test_bare_options_write_into_the_folder_and_paths_where_named(folders) -> None:
    root, bare = folders["root"], folders["bare"]
    assert (bare / "dance.bvh").is_file() and (bare / "dance.mp4").is_file()
    assert (root / "mine.bvh").is_file() and (root / "mine.mp4").is_file()
    assert not (folders["named"] / "dance.bvh").exists()
    inside = folders["inside"]  # a path inside a folder generate is about to make
    assert (inside / "mine.bvh").read_bytes() == (root / "mine.bvh").read_bytes()
    take = parse_bvh(bare / "dance.bvh")
    assert take.frames.shape[0] == json.loads((bare / "result.json").read_text())["frames"]


def test_the_bvh_is_the_export_commands_byte_for_byte(folders) -> None:
    root, bare = folders["root"], folders["bare"]
    assert (bare / "dance.bvh").read_bytes() == (root / "export.bvh").read_bytes()
    # the same seed and song: the other folder's motion, hence its BVH, is the same too
    assert (root / "mine.bvh").read_bytes() == (root / "export.bvh").read_bytes()


def test_the_mp4_streams_last_as_long_as_the_render_commands(folders) -> None:
    root, bare = folders["root"], folders["bare"]
    frames = json.loads((bare / "result.json").read_text())["frames"]
    for stream in ("v", "a"):
        ours, theirs = (
            stream_seconds(bare / "dance.mp4", stream),
            stream_seconds(root / "render.mp4", stream),
        )
        assert ours == pytest.approx(theirs, abs=1e-3), stream
        assert ours == pytest.approx(frames / 30.0, abs=0.05), stream


def test_the_players_body_is_the_bvhs_decoding(folders) -> None:
    """The page's player embeds the decoding the BVH was written from."""
    from cc_motiongen.render.decode import decode_generation

    bare = folders["bare"]
    page = (bare / "report.html").read_text()
    doc = json.loads(
        re.search(r'id="cc-player-data">(.*?)</script>', page).group(1).replace("<\\/", "</")
    )
    shown = doc["motions"][0]
    joints = np.frombuffer(base64.b64decode(shown["joints"]), dtype="<i2").astype(np.float64)
    joints = joints.reshape(shown["frames"], -1, 3) * shown["scale"] + np.asarray(shown["offset"])
    motion, _ = decode_generation(bare)
    assert np.abs(joints - motion.joints).max() <= shown["scale"]  # quantisation only
