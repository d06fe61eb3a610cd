"""The two-pass song schedule (inference/song_batch.py): even phrases in batches, then
the odd ones inpainted at both ends. With the tiny model trained on the built-in corpus (real
denoiser, diffusion and checks), the stub model for the adaptive plan, and an untrained context
model for the fallback: the song is whole, the known blocks hold the neighbours' frames, a phrase
drawn in a batch equals the same phrase drawn alone, ``in_order`` is the loop as it was, the plan
stops each phrase on its own and a context model is generated in order and says so."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from inference_fixtures import FPS, SANITY, condition
from stub_model import identity_normalizer, incoherent_velocity, make_sampler, shifted_accents

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import (
    DiffusionConfig,
    MusicalityConfig,
    RefineConfig,
    SamplingConfig,
    UNetConfig,
    load_settings,
)
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import PhraseSpan, SongAnalysis
from cc_motiongen.errors import ConfigError
from cc_motiongen.inference.draw import phrase_sampling
from cc_motiongen.inference.inpaint import seam_inpaint
from cc_motiongen.inference.sampler import MIN_FRAMES, SpeculativeSampler
from cc_motiongen.inference.song import SongResult, generate_song, phrase_ranges, song_spans
from cc_motiongen.inference.song_batch import span_groups
from cc_motiongen.model.denoiser import build_denoiser
from cc_motiongen.model.diffusion import GaussianDiffusion
from cc_motiongen.output.folder import write_generation
from cc_motiongen.results import GenerationResult
from cc_motiongen.types import AudioFeatures, MotionDim
from tiny_model import TinyRun

# Five phrases whose frames differ by rounding (60, 61, 59, 61) and a shorter tail (44).
EDGES = (0.0, 2.0, 4.03, 6.0, 8.02, 9.5)
OVERLAP = 8
# the two-pass schedule is asked for explicitly: the default is in order (docs/inference.md)
FAST = {"steps": 3, "num_candidates": 2, "return_all": True, "song_schedule": "two_pass"}
EXACT = {"frame_grid": "native", "project_x0": False}  # the drawn frames are the fixed ones


def analysis(edges: tuple[float, ...] = EDGES) -> SongAnalysis:
    cond = condition(edges[-1])
    spans = tuple(
        PhraseSpan(i, "phrase", a, b, 1, np.array([]), 120.0)
        for i, (a, b) in enumerate(itertools.pairwise(edges))
    )
    features = AudioFeatures.from_stacked(cond.features, cond.fps)
    return SongAnalysis(features, 120.0, cond.beat_times, 0, edges[-1], phrases=spans)


def tiny_sampler(tiny_run: TinyRun, refine: bool = False, **sampling: object) -> SpeculativeSampler:
    settings = load_settings(refine={"enabled": refine}, sampling={**FAST, **sampling})
    return SpeculativeSampler.from_model(load_model(tiny_run.model), settings)


def song_of(sampler: SpeculativeSampler, song: SongAnalysis | None = None) -> SongResult:
    return generate_song(sampler, song or analysis(), sampler.sampling)


def same_motion(a: np.ndarray, b: np.ndarray, atol: float = 1e-4) -> None:
    """Equal up to the phase's wrap and the quaternions' norm and sign (the known blocks are
    resampled, which wraps the phase and renormalises the quaternions)."""
    d = a - b
    d[..., MotionDim.PHASE] = (d[..., MotionDim.PHASE] + 0.5) % 1.0 - 0.5
    q = [m[..., MotionDim.QUATERNION] / np.linalg.norm(m[..., MotionDim.QUATERNION], axis=-1,
                                                       keepdims=True) for m in (a, b)]  # fmt: skip
    q = [x * np.sign(x[..., :1] + 1e-12) for x in q]
    d[..., MotionDim.QUATERNION] = q[0] - q[1]
    assert np.abs(d).max() <= atol, np.abs(d).max(axis=tuple(range(d.ndim - 1)))


def by_seed(result: GenerationResult) -> dict[int, np.ndarray]:
    return {c.seed: c.motion for c in result.candidates}


def test_two_pass_song_is_whole_and_recorded(tiny_run: TinyRun, tmp_path: Path) -> None:
    sampler = tiny_sampler(tiny_run, refine=True)
    song = song_of(sampler)
    result = song.result
    assert result.schedule == "two_pass" and song.history == ()
    assert result.best.motion.shape == (round(EDGES[-1] * FPS), MotionDim.CHANNELS)
    ranges = phrase_ranges(song_spans(analysis(), FPS), round(EDGES[-1] * FPS), FPS)
    assert [(p.start_frame, p.end_frame) for p in result.phrases] == ranges
    for i, phrase in enumerate(result.phrases):
        base = sampler.sampling.seed + 1000 * i
        assert phrase.result.metrics.num_samples == 2
        assert sorted(by_seed(phrase.result)) == [base, base + 1]
        assert phrase.result.best.seed in (base, base + 1)
        before = OVERLAP if i % 2 else 0  # odd: the neighbours' frames on both sides
        after = OVERLAP if i % 2 and i + 1 < len(ranges) else 0
        assert phrase.result.best.motion.shape[0] == before + (ranges[i][1] - ranges[i][0]) + after
        assert phrase.result.metrics.diffusion_time_s > 0
    passed = result.best.sanity.passed
    assert result.verdict.status == ("ok" if passed else "song_failed_sanity")
    assert result.verdict.message.startswith(
        f"5 phrases stitched; the whole song {'passes' if passed else 'fails'} the sanity checks"
    )
    assert result.metrics.num_samples == 10
    doc = json.loads((write_generation(tmp_path, result, song.condition) / "result.json")
                     .read_text())  # fmt: skip
    assert doc["details"]["song_schedule"] == "two_pass" and len(doc["phrases"]) == 5


def test_odd_phrases_carry_their_neighbours_frames_at_both_ends(tiny_run: TinyRun) -> None:
    song = song_of(tiny_sampler(tiny_run, **EXACT)).result
    motion = song.best.motion
    for phrase in song.phrases[1::2]:
        first, last = phrase.start_frame, phrase.end_frame
        own, after = last - first, OVERLAP if phrase.index + 1 < len(song.phrases) else 0
        for candidate in phrase.result.candidates:  # every drawn candidate, before cutting
            drawn = candidate.motion
            same_motion(drawn[:OVERLAP], motion[first - OVERLAP : first])  # previous phrase's end
            same_motion(drawn[OVERLAP + own :], motion[last : last + after])  # next one's start
        # each seam of the song is a step inside the odd phrase's one drawn candidate
        best = phrase.result.best.motion
        same_motion(motion[first - 1 : first + 1], best[OVERLAP - 1 : OVERLAP + 1])
        if after:
            same_motion(motion[last - 1 : last + 1], best[OVERLAP + own - 1 : OVERLAP + own + 1])


def test_a_phrase_drawn_in_the_batch_equals_it_drawn_alone(tiny_run: TinyRun) -> None:
    # no projection: the song is then its pieces, whose frames the neighbours were given
    sampler = tiny_sampler(tiny_run, project_x0=False)
    song = song_of(sampler).result
    motion, sampling, song_analysis = song.best.motion, sampler.sampling, analysis()
    # phrase 0: pass 1, no inpainting, drawn at its own span (the longest of its group)
    alone = sampler.generate(song_condition(song_analysis, (0.0, 60 / FPS)), 60,
                             phrase_sampling(sampling, 0))  # fmt: skip
    for seed, drawn in by_seed(alone).items():
        np.testing.assert_allclose(by_seed(song.phrases[0].result)[seed], drawn, atol=1e-4)
    # phrase 1: pass 2, inpainted at both ends, over song frames 52:129
    frames, start = OVERLAP + 61 + OVERLAP, 60 - OVERLAP
    cond = song_condition(song_analysis, (start / FPS, (start + frames) / FPS))
    inpaint = seam_inpaint(
        sampler, frames, motion[52:60], motion[121:129], OVERLAP + 61, tempo=cond.tempo
    )
    alone = sampler.generate(cond, frames, phrase_sampling(sampling, 1), inpaint)
    for seed, drawn in by_seed(alone).items():
        np.testing.assert_allclose(by_seed(song.phrases[1].result)[seed], drawn, atol=1e-4)


def in_order_reference(
    sampler: SpeculativeSampler, song: SongAnalysis, sampling: SamplingConfig
) -> np.ndarray:
    """The stitched pieces as the loop drew them before the schedules: phrase by phrase through
    ``sampler.generate``, the first ``overlap`` frames fixed to the previous phrase's end."""
    total = round(song.duration * FPS)
    pieces: list[np.ndarray] = []
    for i, (first, last) in enumerate(phrase_ranges(song_spans(song, FPS), total, FPS)):
        overlap = min(sampling.overlap_frames, first) if pieces else 0
        frames = max(last - first + overlap, MIN_FRAMES)
        start = (first - overlap) / FPS
        cond = song_condition(song, (start, start + frames / FPS))
        previous = np.concatenate(pieces)[-overlap:] if overlap else None
        inpaint = seam_inpaint(sampler, frames, previous, tempo=cond.tempo)
        seed = sampling.model_copy(update={"seed": sampling.seed + 1000 * i})
        result = sampler.generate(cond, frames, seed, inpaint)
        pieces.append(result.best.motion[overlap : overlap + last - first])
    stitched = np.concatenate(pieces)[:total]
    if sampling.project_x0:  # the stitched song is projected onto the contract at its tempo
        whole = song_condition(song, (0.0, song.duration))
        beats = sampler.music_beats(sampling, whole)
        stitched = sampler.projection.time_major(stitched[None], FPS, whole.tempo, beats)[0]
    return stitched


def test_in_order_is_the_loop_as_it_was(tiny_run: TinyRun) -> None:
    sampler = tiny_sampler(tiny_run, song_schedule="in_order")
    song = song_of(sampler)
    assert song.result.schedule == "in_order"
    reference = in_order_reference(sampler, analysis(), sampler.sampling)
    np.testing.assert_array_equal(song.result.best.motion, reference)
    two_pass = song_of(tiny_sampler(tiny_run)).result.best.motion
    assert not np.array_equal(two_pass, reference)  # the schedules differ after phrase 0


def test_span_groups_pad_by_at_most_two_frames() -> None:
    assert span_groups([60, 61, 59, 44, 77, 62]) == [(77, [4]), (62, [0, 1, 5]), (59, [2]),
                                                     (44, [3])]  # fmt: skip
    assert span_groups([60, 61, 59], pad=0) == [(61, [1]), (60, [0]), (59, [2])]


def test_the_plan_stops_each_phrase_on_its_own() -> None:
    """min_passing 1, one candidate per round: the stub hands out bank rows call by call, so
    phrase 0 passes at once, phrase 2 (beside it in pass 1) at its fourth draw, and in pass 2
    phrase 1 at once and phrase 3 at its second."""
    g, b = (lambda k: shifted_accents(0, k)), (lambda k: incoherent_velocity(1.5, k))
    bank = [g(0), b(1), b(2), b(3), g(4), g(5), b(6), g(7)]
    sampler = make_sampler(bank, num_candidates=6, overlap_frames=0, min_passing=1,
                           max_candidates=6, max_batch=1, song_schedule="two_pass")  # fmt: skip
    song = song_of(sampler, analysis((0.0, 4.0, 8.0, 12.0, 16.0))).result
    assert song.schedule == "two_pass"
    assert [p.result.metrics.num_samples for p in song.phrases] == [1, 1, 4, 2]
    assert [p.result.metrics.raw_passed for p in song.phrases] == [1, 1, 1, 1]
    assert sorted(by_seed(song.phrases[2].result)) == [2000, 2001, 2002, 2003]
    assert song.phrases[2].result.best.seed == 2003
    assert song.metrics.num_samples == 8


def context_sampler(schedule: str) -> SpeculativeSampler:
    unet = UNetConfig(base_channels=8, channel_mults=(1, 2), attention_levels=(1,),
                      attention_heads=2, norm_groups=4, time_embed_dim=16, context_dim=16,
                      context_heads=2, context_layers=1, context_history=3,
                      history_context=True)  # fmt: skip
    torch.manual_seed(0)
    return SpeculativeSampler(
        build_denoiser(unet),
        GaussianDiffusion(DiffusionConfig(timesteps=20, prediction="x0")),
        identity_normalizer(),
        fps=FPS,
        unet=unet,
        sampling=SamplingConfig(steps=2, num_candidates=1, song_schedule=schedule),
        sanity=SANITY,
        musicality=MusicalityConfig(),
        refine=RefineConfig(enabled=False),
    )


def test_a_context_model_is_generated_in_order_and_says_so(tmp_path: Path) -> None:
    asked = song_of(context_sampler("two_pass"))
    in_order = song_of(context_sampler("in_order"))
    assert asked.result.schedule == in_order.result.schedule == "in_order"
    assert len(asked.history) == 5  # every phrase was given the phrases before it
    np.testing.assert_array_equal(asked.result.best.motion, in_order.result.best.motion)
    out = write_generation(tmp_path, asked.result, asked.condition)
    assert json.loads((out / "result.json").read_text())["details"]["song_schedule"] == "in_order"


@pytest.mark.parametrize("bad", ["parallel", ""])
def test_song_schedule_is_checked(bad: str) -> None:
    with pytest.raises(ConfigError, match="sampling.song_schedule"):
        load_settings(sampling={"song_schedule": bad})
