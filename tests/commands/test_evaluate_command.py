"""``cc-motiongen evaluate`` as a user runs it: a real subprocess, real music, real files.

``--quick`` end to end on held-out built-in tracks and a folder of real music that also holds a
file that is not audio, one that cannot be decoded and one of white noise (no beat): the command
exits 0, the bad files are listed with their reasons, and ``evaluation.json`` keeps its contract
(strict JSON). A folder with no decodable music and a corpus without motion are one clear line
each (exit 2).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from real_data import shared_data

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "inference"))
from cc_motiongen.evaluation.body import BODY_PHRASE_KEYS
from cli_runner import cli

CONTRACT = (
    "raw_pass_rate",
    "selected_pass_rate",
    "refined_fraction",
    "musicality",
    "musicality_single",
    "musicality_unconditional",
    "musicality_mismatched",
    "bas_music_to_motion",
    "bas_motion_to_music",
    "fid_k",
    "fid_g",
    "div_k",
    "div_g",
)


def _strict(text: str) -> dict:
    def refuse(name: str) -> None:
        raise AssertionError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture()
def music(tmp_path: Path) -> Path:
    folder = tmp_path / "music"
    folder.mkdir()
    shutil.copy(shared_data("loops") / "loop_garzul.flac", folder / "garzul.flac")
    (folder / "broken.ogg").write_bytes(b"OggS" + b"\x00" * 200)  # an Ogg header, no stream
    (folder / "notes.txt").write_text("not music")
    noise = np.random.default_rng(0).normal(0.0, 0.1, 22050 * 8).astype(np.float32)
    sf.write(folder / "noise.wav", noise, 22050)  # decodes, but has no beat to dance to
    return folder


@pytest.mark.slow
def test_quick_evaluation_end_to_end(tmp_path: Path, music: Path) -> None:
    out = tmp_path / "eval"
    run = cli("evaluate", "--quick", "--out", out, "--audio-dir", music, "--data", "builtin")
    assert run.returncode == 0, run.stderr[-2000:]
    doc = _strict((out / "evaluation.json").read_text())
    assert doc["schema_version"] == 1 and doc["device"] and doc["model"]
    assert set(doc["sets"]) == {"data", "audio_dir"}
    audio = doc["sets"]["audio_dir"]
    assert [s["file"] for s in audio["skipped"]] == ["broken.ogg", "noise.wav"]
    assert audio["skipped"][0]["reason"] and "no steady beat" in audio["skipped"][1]["reason"]
    assert audio["n_phrases"] >= 1 and not audio["has_ground_truth"]
    data = doc["sets"]["data"]
    assert data["has_ground_truth"] and data["n_phrases"] == 3
    for record in (audio, data):
        (cell,) = record["cells"]
        assert (cell["candidates"], cell["steps"], cell["guidance"]) == (4, 10, 2.5)
        assert cell["ablation"] is None and cell["wall_s"] > 0 and cell["seconds_per_minute"] > 0
        for name in CONTRACT:
            metric = cell["metrics"][name]
            assert set(metric) == {"value", "low", "high", "n"}, name
        assert any(k.startswith("raw_pass_rate.jerk") for k in cell["metrics"])
        m = cell["metrics"]["musicality"]
        assert m["low"] <= m["value"] <= m["high"] and m["n"] == record["n_phrases"]
        single = record["n_phrases"] == 1  # no other phrase to mismatch with
        for name in BODY_PHRASE_KEYS:  # the decoded body, per phrase
            if single and name == "bas_body_mismatched":
                continue
            metric = cell["metrics"][name]
            assert metric["n"] == record["n_phrases"] and metric["value"] is not None, name
            assert metric["low"] <= metric["value"] <= metric["high"], name
        for name in ("fid_k_body", "fid_g_body", "kid_k_body", "kid_g_body"):
            assert set(cell["metrics"][name]) == {"value", "low", "high", "n"}, name
        assert cell["metrics"]["fid_k_body"]["value"] is None  # 3 phrases: far below 2 x 72
        assert cell["metrics"]["kid_k_body"]["value"] is not None
        proxy = record["proxy_validation"]
        for name in ("musicality_vs_body_bas", "jerk_vs_body_jitter", "sanity_vs_body"):
            assert set(proxy[name]) == {"value", "low", "high", "n"}, name
        assert proxy["candidates"] == 4 and len(proxy["points"]) == record["n_phrases"]
        assert all(len(p["body_bas"]) == 4 for p in proxy["points"])
        assert set(proxy["body_bounds"]) == {"foot_skate_ratio", "head_angle_p95",
                                             "floor_penetration"}  # fmt: skip
    html = (out / "evaluation.html").read_text()
    assert "audio_dir" in html and "broken.ogg" in html
    assert "Proxy validation" in html and "latent proxies against the body" in html
    truth = data["ground_truth"]  # the decoded ground truth, measured like the returned motion
    for name in ("bas_body_music_to_motion", "bas_body_chance", "foot_skate_ratio"):
        assert 0.0 <= truth[name]["value"] <= 1.0 and truth[name]["n"] == 3, name
    assert "wrote" in run.stdout and "musicality" in run.stdout


def test_a_folder_without_decodable_music_is_one_line(tmp_path: Path) -> None:
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "broken.ogg").write_bytes(b"OggS" + b"\x00" * 200)
    run = cli("evaluate", "--quick", "--out", tmp_path / "o", "--audio-dir", folder)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert (
        len(lines) == 1
        and "no decodable music with a steady beat" in lines[0]
        and str(folder) in lines[0]
    )
    assert "broken.ogg" in lines[0] and "Traceback" not in run.stderr


def test_a_corpus_without_motion_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    run = cli("evaluate", "--quick", "--out", tmp_path / "o", "--data", tmp_path / "empty")
    assert run.returncode == 2
    assert "error:" in run.stderr and "Traceback" not in run.stderr
