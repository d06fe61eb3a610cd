"""What a song's record says (inference/song.py -> result.json -> report), with the stub model:
two phrases whose every raw candidate fails and which refinement rescues. The record must say
per phrase what was drawn, what passed as drawn, what was refined and how long it took, and the
song's summary must agree with its phrases."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from inference_fixtures import condition
from stub_model import FRAMES, incoherent_velocity, make_sampler

from cc_motiongen.commands.report import render_report
from cc_motiongen.data.features import PhraseSpan, SongAnalysis
from cc_motiongen.inference.song import SongResult, generate_song
from cc_motiongen.output.folder import write_generation
from cc_motiongen.types import AudioFeatures

PHRASE_S = 4.0  # FRAMES at 30 fps: each phrase is exactly one bank row long
CANDIDATES = 2


def analysis() -> SongAnalysis:
    """Two 4 s phrases of the fixture's 120 bpm condition."""
    cond = condition(2 * PHRASE_S)
    spans = tuple(
        PhraseSpan(i, "phrase", i * PHRASE_S, (i + 1) * PHRASE_S, 2, np.array([]), 120.0)
        for i in range(2)
    )
    features = AudioFeatures.from_stacked(cond.features, cond.fps)
    return SongAnalysis(features, 120.0, cond.beat_times, 0, 2 * PHRASE_S, phrases=spans)


@pytest.fixture(scope="module")
def song(tmp_path_factory: pytest.TempPathFactory) -> tuple[SongResult, Path]:
    bank = [incoherent_velocity(1.5, 0), incoherent_velocity(1.5, 1)]  # fail raw, refinable
    sampler = make_sampler(bank, refine=True, num_candidates=CANDIDATES, overlap_frames=0)
    song = generate_song(sampler, analysis(), sampler.sampling)
    out = write_generation(tmp_path_factory.mktemp("song"), song.result, song.condition)
    render_report(out)
    return song, out


def test_every_phrase_failed_raw_and_was_refined(song: tuple[SongResult, Path]) -> None:
    result = song[0].result
    assert [(p.start_frame, p.end_frame) for p in result.phrases] == [(0, FRAMES), (FRAMES, 240)]
    for phrase in result.phrases:
        m = phrase.result.metrics
        assert (m.num_samples, m.raw_passed) == (CANDIDATES, 0)
        assert phrase.result.verdict.status == "rescued_by_refinement"
        assert phrase.refined and m.refinement_time_s > 0
    m = result.metrics
    assert m.refined_fraction == 1.0 and result.refined
    assert m.refinement_time_s >= sum(p.result.metrics.refinement_time_s for p in result.phrases)
    assert "0 of 4 candidates passed before refinement" in result.verdict.message
    assert "2 of 2 phrases refined" in result.verdict.message
    # two unrelated phrases meet at a seam the stitched checks fail until the song is refined
    assert result.refinement is not None and result.refinement.accepted
    assert result.best.sanity.passed and "refined at its seams (kept)" in result.verdict.message


def test_result_json_phrases_carry_raw_pass_rate_and_refined(
    song: tuple[SongResult, Path],
) -> None:
    doc = json.loads((song[1] / "result.json").read_text())
    phrases = doc["phrases"]
    assert [p["raw_pass_rate"] for p in phrases] == [0.0, 0.0]
    assert [p["refined"] for p in phrases] == [True, True]
    assert [p["drawn"] for p in phrases] == [CANDIDATES, CANDIDATES]
    assert all(p["refinement"]["accepted"] for p in phrases)
    assert doc["selected"]["refined"] is True
    assert doc["metrics"]["refined_fraction"] == np.mean([p["refined"] for p in phrases])
    assert doc["metrics"]["num_samples"] == sum(p["drawn"] for p in phrases)
    phrase_time = sum(p["metrics"]["refinement_time_s"] for p in phrases)
    assert doc["metrics"]["refinement_time_s"] >= phrase_time > 0


def test_html_summary_mentions_the_refinement_and_its_time(song: tuple[SongResult, Path]) -> None:
    doc = json.loads((song[1] / "result.json").read_text())
    page = (song[1] / "report.html").read_text(encoding="utf-8")
    summary = re.search(r'<p class="summary">([^<]*)</p>', page)
    assert summary is not None
    m = doc["metrics"]
    assert summary.group(1).startswith("Refinement: 2 of 2 phrases refined; ")
    cost = f"{m['refinement_time_s']:.2f} s of {m['total_time_s']:.2f} s went to refinement"
    assert cost in summary.group(1)
    table = page[page.index("<h2>Phrases</h2>") : page.index("<h2>Candidates")]
    assert table.count("<tr>") == 3  # header + two phrases
    assert "0 (0%)" in table and "kept: refinement turned a failing candidate" in table


def test_refined_fraction_is_the_share_of_refined_phrases(tmp_path: Path) -> None:
    """Without refinement nothing is refined, and the record says so in every place."""
    bank = [incoherent_velocity(1.5, 0), incoherent_velocity(1.5, 1)]
    sampler = make_sampler(bank, refine=False, num_candidates=CANDIDATES, overlap_frames=0)
    song = generate_song(sampler, analysis(), sampler.sampling)
    doc = json.loads((write_generation(tmp_path, song.result, song.condition) / "result.json")
                     .read_text())  # fmt: skip
    assert [p["refined"] for p in doc["phrases"]] == [False, False]
    assert doc["metrics"]["refined_fraction"] == 0.0 and doc["selected"]["refined"] is False
    assert doc["refinement"] is None and doc["metrics"]["refinement_time_s"] == 0.0
    assert doc["status"] == "song_failed_sanity"


def test_body_beats_are_recorded_for_the_song_and_each_phrase_on_its_own_beats(
    song: tuple[SongResult, Path], tmp_path: Path
) -> None:
    """A decoded body whose speed dips on the song's beats in its first phrase and half a beat
    off in its second: the song's record sits between, each phrase's says which it is, and the
    written result.json and report carry them."""
    from cc_motiongen.inference.on_beat import with_body_beats
    from cc_motiongen.render.decode import DecodedMotion
    from cc_motiongen.render.skeleton import cmu

    result, condition = song[0].result, song[0].condition
    fps = result.fps
    frames = result.best.motion.shape[0]
    t = np.arange(frames) / fps
    period = float(np.median(np.diff(condition.beat_times)))
    offset = np.where(t < FRAMES / fps, 0.0, period / 2)  # the second phrase dips off the beat
    first_beat = float(condition.beat_times[0])
    x = 0.6 * t - 0.8 * period * np.sin(2 * np.pi * (t - first_beat - offset) / period) / (
        4 * np.pi
    )
    sk = cmu()
    joints = np.zeros((frames, len(sk.names), 3))
    joints[..., 0] = x[:, None] + np.arange(len(sk.names))[None, :] * 0.01
    decoded = DecodedMotion(sk, fps, joints[:, 0], np.tile([1.0, 0, 0, 0], (frames, 1)),
                            np.zeros((frames, sk.rotating.size, 3)), joints)  # fmt: skip
    recorded = with_body_beats(result, decoded, condition)
    on, off = (p.result.body_beat for p in recorded.phrases)
    assert on is not None and off is not None and recorded.body_beat is not None
    # every beat of the first phrase but the one on frame 0 (an end frame is never a minimum)
    assert on.music_to_motion >= 7 / 8 - 1e-9 and on.motion_to_music > 0.95
    assert off.music_to_motion < 0.2
    assert off.music_to_motion < recorded.body_beat.music_to_motion < on.music_to_motion
    assert 0.0 < on.chance < 0.6
    out = write_generation(tmp_path / "g", recorded, condition)
    render_report(out)
    doc = json.loads((out / "result.json").read_text())
    assert doc["body_beat"]["music_to_motion"] == recorded.body_beat.music_to_motion
    assert [p["body_beat"]["chance"] for p in doc["phrases"]] == [on.chance, off.chance]
    html = (out / "report.html").read_text()
    assert f"{on.music_to_motion:.2f}, chance {on.chance:.2f}" in html  # the phrase table
    assert "On the beat: " in html
