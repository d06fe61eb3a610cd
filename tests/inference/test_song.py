"""Whole songs with the bundled model: ``generate --audio`` on a real 60 s song and a 3 s clip,
and the one-command demo, as a user runs them (real subprocesses, real audio)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from cc_motiongen.config import load_settings
from cc_motiongen.data.features import PhraseSpan
from cc_motiongen.inference.generation import BUNDLED_MODEL
from cc_motiongen.inference.song import merge_short
from cc_motiongen.output.record import METRIC_NAMES
from cc_motiongen.validation.sanity import SanityChecker
from cli_runner import cli

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]
MUSIC = REPO / ".." / "shared" / "data" / "music"
SONG = "Karissa_Hobbs_-_Lets_Go_Fishin.ogg"
FAST = ("--candidates", "4", "--steps", "10")
FPS = 30.0


def clip(src: Path, seconds: float, dest: Path) -> Path:
    y, sr = sf.read(src, dtype="float32", always_2d=True)
    sf.write(dest, y[: int(seconds * sr)].mean(axis=1), sr)
    return dest


@pytest.fixture(scope="module")
def songs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, float]]:
    if not (MUSIC / SONG).is_file():
        pytest.skip(f"real music {MUSIC / SONG} is absent")
    root = tmp_path_factory.mktemp("songs")
    long = clip(MUSIC / SONG, 60.0, root / "song60.wav")
    short = clip(MUSIC / SONG, 3.0, root / "clip3.wav")
    outs: dict[str, tuple[Path, float]] = {}
    for name, path, seed in (("long", long, 0), ("again", long, 0), ("short", short, 0)):
        out = root / name
        done = cli(
            "generate", "--audio", path, "--out", out, "--seed", str(seed), *FAST, timeout=900
        )
        assert done.returncode == 0, done.stderr
        outs[name] = (out, sf.info(path).duration)
    return outs


def test_bundled_model_ships_inside_the_package() -> None:
    assert (BUNDLED_MODEL / "MANIFEST.json").is_file()
    size = sum(p.stat().st_size for p in BUNDLED_MODEL.iterdir())
    assert size < 20 * 2**20


@pytest.mark.parametrize("name", ["long", "short"])
def test_best_spans_the_whole_song_and_passes_across_seams(
    songs: dict[str, tuple[Path, float]], name: str
) -> None:
    out, duration = songs[name]
    for file in ("best.npy", "candidates.npz", "result.json", "report.png", "report.html"):
        assert (out / file).is_file(), file
    best = np.load(out / "best.npy", allow_pickle=False)
    assert abs(best.shape[0] - round(duration * FPS)) <= 1
    assert best.shape[1] == 25
    doc = json.loads((out / "result.json").read_text())
    assert set(METRIC_NAMES) <= set(doc["metrics"])
    assert doc["phrases"], "a song lists its phrases"
    frames = [(p["start_frame"], p["end_frame"]) for p in doc["phrases"]]
    assert frames[0][0] == 0 and frames[-1][1] == best.shape[0]
    assert all(a[1] == b[0] for a, b in itertools.pairwise(frames))
    report = SanityChecker(load_settings().sanity).check_batch(best[None], FPS, None)[0]
    assert report.passed, report.summary()
    assert doc["metrics"]["selected_passed"] is True


def test_long_song_has_several_phrases_and_repeats_bit_for_bit(
    songs: dict[str, tuple[Path, float]],
) -> None:
    out, _ = songs["long"]
    again, _ = songs["again"]
    assert len(json.loads((out / "result.json").read_text())["phrases"]) >= 4
    for name in ("best.npy", "candidates.npz"):
        assert (out / name).read_bytes() == (again / name).read_bytes(), name


def test_demo_writes_a_report(tmp_path: Path) -> None:
    done = cli("demo", "--out", tmp_path / "demo", timeout=900)
    assert done.returncode == 0, done.stderr
    html = tmp_path / "demo" / "report.html"
    assert str(html.resolve()) in done.stdout
    assert "data:image/png;base64," in html.read_text()
    best = np.load(tmp_path / "demo" / "best.npy", allow_pickle=False)
    assert best.shape[0] == pytest.approx(16.0 * FPS, abs=1)


def _span(start: float, end: float, kind: str = "phrase") -> PhraseSpan:
    return PhraseSpan(0, kind, start, end, 4, np.array([]), 120.0)


def test_short_phrases_merge_into_neighbours() -> None:
    spans = [_span(0.0, 0.2, "lead_in"), _span(0.2, 8.2), _span(8.2, 16.2), _span(16.2, 16.4)]
    assert merge_short(spans, 0.6) == [(0.0, 8.2, "phrase"), (8.2, 16.4, "phrase")]
    assert merge_short([_span(0.0, 0.3)], 0.6) == [(0.0, 0.3, "phrase")]
