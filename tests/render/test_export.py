"""BVH export through two readers, the MP4 streams, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from cc_motiongen.data.bvh import parse_bvh
from cc_motiongen.errors import CCMGError
from cc_motiongen.output.folder import seal_generation
from cc_motiongen.render.bvh_out import write_bvh
from cc_motiongen.render.checks import check_fps
from cc_motiongen.render.decode import decode_motion
from cc_motiongen.types import MotionDim

FRAMES = 60


PHRASE_RECORD = Path(__file__).resolve().parents[1] / "output" / "fixtures" / "phrase.result.json"


def generation_folder(root: Path, z: np.ndarray, fps: float = 30.0) -> Path:
    """A generation folder of ``z`` (the three files load_generation reads: result.json a
    phrase's record, tests/output/fixtures, at ``fps`` and ``z``'s frames) with its music."""
    out = root / "gen"
    out.mkdir()
    music = out / "music.wav"
    t = np.arange(int(22050 * z.shape[0] / fps)) / 22050
    sf.write(music, (0.2 * np.sin(2 * np.pi * 220 * t)).astype(np.float32), 22050)
    np.save(out / "best.npy", z.astype(np.float32))
    np.savez(out / "candidates.npz", motion=z[None].astype(np.float32))
    doc = json.loads(PHRASE_RECORD.read_text())
    doc |= {"fps": fps, "frames": int(z.shape[0])}
    doc["input"] = {"features": None, "audio": str(music), "audio_sha256": None}
    (out / "result.json").write_text(json.dumps(doc))
    return seal_generation(out)


def test_bvh_reads_back_in_our_parser_and_a_third_party_reader(cmu_decoded, tmp_path) -> None:
    from bvh import Bvh  # the registry's `bvh` package (dev extras)

    path = write_bvh(tmp_path / "dance.bvh", cmu_decoded)
    ours = parse_bvh(path)
    theirs = Bvh(path.read_text())
    joints = [j for j in ours.joints if not j.end_site]
    assert len(theirs.get_joints_names()) == len(joints) == 31
    assert theirs.nframes == ours.frames.shape[0] == cmu_decoded.frames
    assert theirs.frame_time == pytest.approx(ours.frame_time) == pytest.approx(1 / 30)
    assert theirs.joint_channels("Hips")[3:] == ["Zrotation", "Yrotation", "Xrotation"]
    first = [float(v) for v in theirs.frames[0]]
    np.testing.assert_allclose(first, ours.frames[0], atol=1e-9)


def test_bvh_at_another_fps_keeps_the_duration(cmu_decoded, tmp_path) -> None:
    take = parse_bvh(write_bvh(tmp_path / "d60.bvh", cmu_decoded, fps=60.0))
    assert take.fps == pytest.approx(60.0)
    assert take.frames.shape[0] == round(cmu_decoded.duration * 60)


@pytest.mark.slow
def test_export_and_render_commands_on_a_generation_folder(cmu_latent, tmp_path) -> None:
    import imageio_ffmpeg

    out = generation_folder(tmp_path, cmu_latent[:FRAMES])
    run = [sys.executable, "-m", "cc_motiongen"]
    done = subprocess.run(
        [*run, "export", str(out), "--bvh", str(out / "d.bvh")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert parse_bvh(out / "d.bvh").frames.shape[0] == FRAMES
    done = subprocess.run(
        [*run, "render", str(out), "--mp4", str(out / "d.mp4")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    probe = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(out / "d.mp4")],
        capture_output=True,
        text=True,
        check=False,
    ).stderr
    assert "Video: h264" in probe and "Audio: aac" in probe
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out / "d.mp4"))
    assert frames == FRAMES
    assert seconds == pytest.approx(FRAMES / 30, abs=1 / 30)
    assert not list(out.glob(".*tmp*"))


def _latent(cmu_latent: np.ndarray) -> np.ndarray:
    return cmu_latent[:10].astype(np.float32).copy()


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda z: z[:, :24], "(F, 25)"),
        (lambda z: z[:1], "F >= 2"),
        (lambda z: z.astype(np.int32), "float"),
        (lambda z: np.where(np.arange(10)[:, None] == 3, np.nan, z), "non-finite frames"),
        (lambda z: np.concatenate([z[:, :9], 0 * z[:, 9:13], z[:, 13:]], 1), "zero norm"),
    ],
)
def test_bad_latents_are_refused_naming_file_and_finding(cmu_latent, make, words) -> None:
    with pytest.raises(CCMGError) as err:
        decode_motion(make(_latent(cmu_latent)), 30.0, source="best.npy")
    assert words in str(err.value)
    assert "best.npy" in str(err.value)


@pytest.mark.parametrize("fps", [0, -30, float("nan"), "fast"])
def test_bad_fps_is_refused(fps) -> None:
    with pytest.raises(CCMGError, match="frame rate"):
        check_fps(fps, "result.json")


def test_failed_export_leaves_nothing_half_written(cmu_latent, tmp_path) -> None:
    out = generation_folder(tmp_path, cmu_latent[:FRAMES])
    np.save(out / "best.npy", cmu_latent[:FRAMES, :20])
    seal_generation(out)  # a folder whose manifest holds: its content is what is refused
    done = subprocess.run(
        [sys.executable, "-m", "cc_motiongen", "export", str(out), "--bvh", str(out / "d.bvh")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode != 0
    assert "best.npy" in done.stdout + done.stderr
    assert not (out / "d.bvh").exists()
    assert MotionDim.CHANNELS == 25
