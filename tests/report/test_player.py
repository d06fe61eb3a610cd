"""The dance player of report.html (cc_motiongen/report/player.py): what the page embeds, that it
loads nothing from the network, the music's length, the candidate choice, the silent player,
and the phrase table's markup. The browser test is tests/render/test_browser.py."""

from __future__ import annotations

import base64
import io
import json
import re
import subprocess
import sys
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import soundfile as sf
from player_folders import phrase_folder, song_folder
from stub_model import stub_generation

from cc_motiongen.commands.report import render_report
from cc_motiongen.output.folder import load_generation, seal_generation
from cc_motiongen.render.decode import decode_motion
from cc_motiongen.report.player import AUDIO_RATE, SHOWN_CANDIDATES, shown_motions
from cc_motiongen.report.summary import PHRASE_HEADER
from real_data import shared_data

CREDIT = "http://mocap.cs.cmu.edu/"


class Links(HTMLParser):
    """Every tag, and every URL-bearing attribute with its tag."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.urls: list[tuple[str, str, str]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        for name, value in attrs:
            if name in ("src", "href", "poster", "data", "srcset", "action") and value:
                self.urls.append((tag, name, value))


def links(page: str) -> Links:
    parser = Links()
    parser.feed(page)
    return parser


def page_of(out: Path) -> str:
    return (out / "report.html").read_text(encoding="utf-8")


def player_data(page: str) -> dict[str, Any]:
    found = re.search(r'<script type="application/json" id="cc-player-data">(.*?)</script>', page)
    assert found is not None
    return json.loads(found.group(1))


def joints_of(motion: dict[str, Any]) -> np.ndarray:
    q = np.frombuffer(base64.b64decode(motion["joints"]), dtype="<i2").reshape(
        motion["frames"], -1, 3
    )
    return q * motion["scale"] + np.asarray(motion["offset"])


@pytest.fixture(scope="module")
def phrase(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = phrase_folder(tmp_path_factory.mktemp("phrase"))
    render_report(out)
    return out


@pytest.fixture(scope="module")
def song(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = song_folder(tmp_path_factory.mktemp("song"))
    render_report(out)
    return out


def test_the_page_loads_nothing_from_the_network(phrase: Path) -> None:
    page = page_of(phrase)
    found = links(page)
    assert "link" not in found.tags and "iframe" not in found.tags
    external = [(t, n, v) for t, n, v in found.urls if not v.startswith("data:")]
    assert external == [("a", "href", CREDIT)]  # the motion-capture credit, nothing loaded
    kinds = sorted({v.split(";")[0] for _, _, v in found.urls if v.startswith("data:")})
    assert kinds == ["data:audio/ogg", "data:image/png"]
    assert "<script src" not in page and not re.search(r"url\((?!data:)", page)
    assert re.findall(r"https?://[^\s\"'<>]+", page) == [CREDIT]
    assert "window.ccPlayer" in page and '<canvas id="cc-figure"' in page


def test_the_music_is_inline_ogg_as_long_as_the_motion(phrase: Path) -> None:
    page = page_of(phrase)
    found = re.search(r'<audio id="cc-audio"[^>]*src="data:audio/ogg;base64,([^"]+)"', page)
    assert found is not None
    ogg = base64.b64decode(found.group(1))
    samples, rate = sf.read(io.BytesIO(ogg))
    data = player_data(page)
    assert rate == AUDIO_RATE and samples.ndim == 1  # mono, resampled from 44.1 kHz stereo
    assert samples.size == round(data["duration"] * AUDIO_RATE)
    assert data["duration"] == pytest.approx(120 / 30.0)
    assert len(ogg) < 40_000  # 4 s: well under 10 kB/s
    assert np.abs(samples).max() > 0.1  # the music, not silence


SONG_SECONDS = 360.0  # a six-minute song: libsndfile crashed on one Vorbis write of 95 s or more


@pytest.mark.slow
def test_a_six_minute_song_is_encoded_whole(tmp_path: Path) -> None:
    """A real recording tiled to six minutes, encoded in a child process (a crash of the encoder
    is then this test's failure, not the test run's end): as long as asked, and the music."""
    real, rate = sf.read(
        shared_data("music") / "Karissa_Hobbs_-_Lets_Go_Fishin.ogg", dtype="float32"
    )
    song = np.tile(real, 3)[: round(SONG_SECONDS * rate)]
    assert rate == AUDIO_RATE and song.size == round(SONG_SECONDS * rate)
    sf.write(tmp_path / "six.wav", song, rate)
    code = (
        "import sys; from pathlib import Path; from cc_motiongen.report.player import ogg_audio;"
        "sys.stdout.buffer.write(ogg_audio(Path(sys.argv[1]), float(sys.argv[2])))"
    )
    child = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "six.wav"), str(SONG_SECONDS)],
        capture_output=True,
        timeout=300,
    )
    assert child.returncode == 0, child.stderr.decode(errors="replace")[-2000:]
    decoded, decoded_rate = sf.read(io.BytesIO(child.stdout), dtype="float32")
    assert decoded_rate == AUDIO_RATE and decoded.size == song.size
    assert np.corrcoef(decoded, song)[0, 1] > 0.98  # lossy, but the same music throughout
    tail = slice(-round(10 * rate), None)  # the last block too, not silence
    assert np.corrcoef(decoded[tail], song[tail])[0, 1] > 0.98


def test_the_page_draws_the_decoding_it_is_given(tmp_path: Path) -> None:
    out = phrase_folder(tmp_path / "given")
    data = load_generation(out)
    decoded = decode_motion(data.best, data.fps)
    render_report(out, decoded=decoded)
    motion = player_data(page_of(out))["motions"][0]
    assert motion["label"] == "returned motion (best.npy)"
    assert motion["frames"] == decoded.frames == data.best.shape[0]
    error = np.abs(joints_of(motion) - decoded.joints).max()
    assert error <= motion["scale"] / 2 + 1e-9 and motion["scale"] < 1e-4  # < 0.1 mm steps


def test_the_candidate_choice_lists_the_best_and_a_few_others(phrase: Path) -> None:
    page = page_of(phrase)
    options = re.findall(r'<option value="(\d+)">([^<]*)</option>', page)
    data = load_generation(phrase)
    ranked = [int(i) for i in data.arrays["index"]]
    # the top candidate passed and was returned as drawn (refine.when "failing"): it is the
    # returned motion, so the choice lists the next three instead of repeating it
    assert np.array_equal(data.arrays["motion"][0], data.best)
    expected = ["returned motion (best.npy)"] + [
        f"candidate {i} (rank {r}, passed)" for r, i in list(enumerate(ranked))[1:4]
    ]
    assert [label for _, label in options] == expected
    assert len(options) == SHOWN_CANDIDATES == len(player_data(page)["motions"])
    bones = player_data(page)["parents"]
    assert len(bones) == joints_of(player_data(page)["motions"][1]).shape[1]


def test_a_candidate_that_cannot_be_decoded_is_named_not_drawn(phrase: Path) -> None:
    data = load_generation(phrase)
    nan_row = int(np.flatnonzero(~np.isfinite(data.arrays["motion"]).all(axis=(1, 2)))[0])
    order = [nan_row, *[k for k in range(data.arrays["motion"].shape[0]) if k != nan_row]]
    arrays = {
        **data.arrays,
        "motion": data.arrays["motion"][order],
        "motion_index": data.arrays["motion_index"][order],
    }
    shown, notes = shown_motions(phrase, replace(data, arrays=arrays), None)
    index = int(data.arrays["motion_index"][nan_row])
    assert len(shown) == SHOWN_CANDIDATES
    assert len(notes) == 1 and notes[0].startswith(f"candidate {index} (rank ")
    assert "non-finite frames" in notes[0]


def test_without_a_song_file_the_player_plays_silently_and_says_so(tmp_path: Path) -> None:
    out = stub_generation(tmp_path / "features")
    render_report(out)
    page = page_of(out)
    assert '<audio id="cc-audio"' not in page and "window.ccPlayer" in page
    assert "playing silently (generated from features: no song file)" in page
    doc = json.loads((out / "result.json").read_text())
    doc["input"] = {"features": None, "audio": str(tmp_path / "gone.wav")}
    (out / "result.json").write_text(json.dumps(doc))
    seal_generation(out)
    render_report(out)
    assert f"the music file {tmp_path / 'gone.wav'} is not found" in page_of(out)


def test_the_phrase_table_fits_the_page(song: Path) -> None:
    page = page_of(song)
    found = re.search(r'<h2>Phrases</h2><div class="table-wrap phrases"><table>(.*?)</table>', page)
    assert found is not None
    rows = re.findall(r"<tr>(.*?)</tr>", found.group(1))
    assert re.findall(r"<th>([^<]*)</th>", rows[0]) == list(PHRASE_HEADER)
    assert len(rows) == 3 and rows[1].startswith("<td>0</td><td>phrase</td><td>0.00</td>")
    assert page.count("<table") == page.count('<div class="table-wrap')  # every table boxed
    assert ".table-wrap{max-width:100%;overflow-x:auto}" in page
    timeline = player_data(page)
    assert timeline["phrases"] == [[0.0, 4.0], [4.0, 8.0]]
    assert timeline["beats"][:3] == [0.0, 0.5, 1.0] and timeline["duration"] == 8.0
    assert "<select" not in page  # a song keeps one motion: nothing to choose
