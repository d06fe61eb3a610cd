"""``cc-motiongen generate`` and ``report`` end to end, as a user runs them: real subprocesses,
a built-in phrase and a tiny model trained in the test session (tiny_model.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cc_motiongen.inference.generation import BUNDLED_MODEL
from cc_motiongen.output.record import METRIC_NAMES
from cli_runner import cli
from real_data import shared_data
from tiny_model import TinyRun

pytestmark = pytest.mark.slow
OUTPUTS = ("best.npy", "candidates.npz", "result.json", "report.png", "report.html")
BYTE_IDENTICAL = ("best.npy", "candidates.npz")
FAST = ("--candidates", "4", "--steps", "5")
OTHER_SEED = 100  # seeds 100..103 share no candidate with 0..3 (seed + k per candidate)


def generate(run: TinyRun, out: Path, seed: int) -> Path:
    done = cli(
        "generate", "--model", run.model, "--features", run.phrase, "--out", out,
        "--seed", str(seed), *FAST,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def outs(tiny_run: TinyRun, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("generate")
    return {
        "a": generate(tiny_run, root / "a", 0),
        "again": generate(tiny_run, root / "again", 0),
        "other": generate(tiny_run, root / "other", OTHER_SEED),
    }


def without_timings(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc["metrics"] = {k: v for k, v in doc["metrics"].items() if not k.endswith("_time_s")}
    return doc


def test_generate_writes_every_file_and_metric(outs: dict[str, Path], tiny_run: TinyRun) -> None:
    out = outs["a"]
    for name in OUTPUTS:
        assert (out / name).is_file(), name
    result = json.loads((out / "result.json").read_text())
    assert list(result["metrics"]) == list(METRIC_NAMES)
    assert all(isinstance(v, int | float) for v in result["metrics"].values())
    assert result["metrics"]["num_samples"] == 4
    meta = json.loads((tiny_run.phrase.parent / "metadata.json").read_text())
    phrase = next(p for p in meta["phrases"] if p["phrase_id"] == tiny_run.phrase.name[:4])
    best = np.load(out / "best.npy")
    assert best.dtype == np.float32 and best.shape == (round(phrase["duration"] * 30), 25)
    assert result["fps"] == 30.0 and result["frames"] == best.shape[0]
    stored = json.loads((tiny_run.model / "config.json").read_text())["diffusion"]
    assert result["sampling"]["timestep_spacing"] == stored["timestep_spacing"]  # the model's
    assert sorted(c["seed"] for c in result["candidates"]) == [0, 1, 2, 3]
    for cand in result["candidates"]:
        assert len(cand["checks"]) >= 10
        assert set(cand["beat_alignment"]) >= {"music_to_motion", "motion_to_music"}
        assert cand["score"] is None or "components" in cand["score"]
    beat = result["body_beat"]  # the decoded body against the music, beside its chance level
    assert set(beat) == {"music_to_motion", "motion_to_music", "chance", "beats_per_s", "sigma_s"}
    assert 0.0 <= beat["music_to_motion"] <= 1.0 and 0.0 < beat["chance"] < 1.0
    html = (out / "report.html").read_text()
    assert f"On the beat: {beat['music_to_motion']:.2f}, chance {beat['chance']:.2f}" in html
    with np.load(out / "candidates.npz") as npz:
        assert npz["motion"].shape == (1, *best.shape)  # no --all: only the best
        np.testing.assert_array_equal(npz["motion"][0], best)
        assert npz["seed"].shape == (4,)


def test_same_seed_is_byte_identical(outs: dict[str, Path]) -> None:
    for name in BYTE_IDENTICAL:
        assert (outs["a"] / name).read_bytes() == (outs["again"] / name).read_bytes(), name
    assert without_timings(outs["a"] / "result.json") == without_timings(
        outs["again"] / "result.json"
    )
    # and byte for byte once the *_time_s values are taken out of the text
    strip = lambda p: [ln for ln in p.read_text().splitlines() if "_time_s" not in ln]  # noqa: E731
    assert strip(outs["a"] / "result.json") == strip(outs["again"] / "result.json")


def test_different_seed_differs(outs: dict[str, Path]) -> None:
    assert (outs["a"] / "best.npy").read_bytes() != (outs["other"] / "best.npy").read_bytes()
    seeds = json.loads((outs["other"] / "result.json").read_text())["candidates"]
    assert sorted(c["seed"] for c in seeds) == [OTHER_SEED + k for k in range(4)]


def test_report_command_re_renders(outs: dict[str, Path]) -> None:
    out = outs["other"]
    (out / "report.png").unlink()
    (out / "report.html").unlink()
    done = cli("report", out)
    assert done.returncode == 0, done.stderr
    assert (out / "report.png").stat().st_size > 10_000 and (out / "report.html").is_file()


def test_all_and_adaptive_options(tiny_run: TinyRun, tmp_path: Path) -> None:
    done = cli(
        "generate", "--model", tiny_run.run, "--features", tiny_run.phrase, "--out", tmp_path,
        "--steps", "3", "--candidates", "2", "--min-passing", "1", "--max-candidates", "4",
        "--all", "--no-refine",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "result.json").read_text())
    n = result["metrics"]["num_samples"]
    passed = sum(c["passed"] for c in result["candidates"])
    assert n in (2, 4) and (passed >= 1 or n == 4)  # stops at the first pass or the budget
    assert result["refinement"] is None and result["metrics"]["refinement_time_s"] == 0.0
    with np.load(tmp_path / "candidates.npz") as npz:
        assert npz["motion"].shape[0] == n  # --all keeps every motion


def test_without_model_the_bundled_one_is_used(tiny_run: TinyRun, tmp_path: Path) -> None:
    done = cli("generate", "--features", tiny_run.phrase, "--out", tmp_path, *FAST)
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "result.json").read_text())
    assert Path(doc["model"]["path"]) == BUNDLED_MODEL
    done = cli("generate", "--model", tmp_path / "missing", "--features", tiny_run.phrase,
               "--out", tmp_path)  # fmt: skip
    assert done.returncode == 2 and "model folder not found" in done.stderr
    done = cli("generate", "--model", tiny_run.model, "--out", tmp_path)
    assert done.returncode == 2 and "exactly one of --features" in done.stderr


def test_generate_from_an_audio_file(tiny_run: TinyRun, tmp_path: Path) -> None:
    """A real drum loop (4 bars of 120 bpm in 8 s), analysed in memory as one condition."""
    loop = shared_data("loops") / "loop_garzul.flac"
    done = cli(
        "generate", "--model", tiny_run.model, "--audio", loop, "--out", tmp_path,
        "--steps", "3", "--candidates", "2", "--no-refine",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["condition"]["duration_s"] == pytest.approx(8.0, abs=0.05)
    assert result["frames"] == round(result["condition"]["duration_s"] * 30)
    assert result["condition"]["num_beats"] >= 12 and result["input"]["audio"] == str(loop)
    song = result["body_beat"]
    assert f"on the beat: {song['music_to_motion']:.2f}, chance {song['chance']:.2f}" in done.stdout
    for phrase in result.get(
        "phrases", []
    ):  # each phrase's own figure, on its own frames and beats
        record = phrase["body_beat"]
        assert 0.0 <= record["music_to_motion"] <= 1.0 and 0.0 < record["chance"] < 1.0
