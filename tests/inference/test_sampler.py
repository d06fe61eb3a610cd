"""Speculative sampling with a stubbed denoiser that returns known candidates.

The stub (stub_model.py) hands out the rows of a bank of physical motions, candidate k = row k
with seed ``seed + k``. The real SanityChecker and MusicalityScorer judge them, so the expected
order is written down by hand from how each bank row was built.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from inference_fixtures import condition
from stub_model import (
    BANK,
    EXPECTED_ORDER,
    FRAMES,
    incoherent_velocity,
    jerky,
    make_sampler,
    non_finite,
)

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import SamplingConfig, load_settings
from cc_motiongen.errors import ConfigError
from cc_motiongen.inference.generation import BUNDLED_MODEL
from cc_motiongen.inference.plan import plan
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.inference.select import rank_candidates
from cc_motiongen.model.guidance import sampling_scales
from cc_motiongen.output.folder import jsonable
from cc_motiongen.types import AudioCondition, MotionDim


def test_candidates_are_the_bank_rows_with_their_seeds() -> None:
    sampler = make_sampler(BANK, seed=10, max_batch=3)
    result = sampler.generate(condition(), FRAMES)
    for cand in result.candidates:
        assert cand.seed == 10 + cand.index
        np.testing.assert_allclose(cand.motion, BANK[cand.index], atol=1e-6, equal_nan=True)
    # rounds of at most max_batch: 3 + 3 + 2, each with the condition expanded over its rows
    seen = sampler.denoiser.audio_seen
    assert [a.shape[0] for a in seen] == [3, 3, 2]
    assert all(a.shape[1:] == (163, FRAMES) and torch.equal(a[0], a[-1]) for a in seen)


def test_ranking_passed_by_score_then_failed_least_bad_first() -> None:
    result = make_sampler(BANK, max_batch=3).generate(condition(), FRAMES)
    assert [c.index for c in result.candidates] == EXPECTED_ORDER
    assert result.best.index == 3 and result.best.sanity.passed
    passing = [c for c in result.candidates if c.sanity.passed]
    scores = [c.score.total for c in passing]
    assert scores == sorted(scores, reverse=True) and len(set(scores)) == 4
    assert all(c.score is None for c in result.candidates if not c.sanity.passed)
    m = result.metrics
    assert m.num_samples == 8 and m.sanity_pass_rate == 0.5 and m.selected_passed
    assert m.best_score == pytest.approx(scores[0])
    assert m.mean_score == pytest.approx(np.mean(scores))
    assert result.verdict.status == "ok" and "4 of 8 passed" in result.verdict.message
    assert m.refined_fraction == 0.0 and result.refinement is None and not result.refined
    assert all(c.beat_alignment is not None for c in result.candidates)


def test_rank_is_the_same_whatever_the_drawing_order() -> None:
    result = make_sampler(BANK).generate(condition(), FRAMES)
    shuffled = [result.candidates[i] for i in (5, 0, 7, 2, 4, 1, 6, 3)]
    assert [c.index for c in rank_candidates(shuffled)] == EXPECTED_ORDER


def test_only_the_best_is_returned_unless_asked() -> None:
    result = make_sampler(BANK, return_all=False).generate(condition(), FRAMES)
    assert [c.index for c in result.candidates] == [3]
    assert result.metrics.num_samples == 8


def test_adaptive_mode_stops_once_k_candidates_pass() -> None:
    # rounds of 2: (0 fail, 1 pass) (2 fail, 3 pass) -> 2 passes after 4 of the budget of 8
    sampler = make_sampler(BANK, num_candidates=2, min_passing=2, max_candidates=8, seed=5)
    result = sampler.generate(condition(), FRAMES)
    assert result.metrics.num_samples == 4
    assert sorted(c.seed for c in result.candidates) == [5, 6, 7, 8]  # seeds keep counting
    assert sum(c.sanity.passed for c in result.candidates) == 2
    assert result.best.index == 3


def test_adaptive_mode_spends_the_budget_when_too_few_pass() -> None:
    sampler = make_sampler(BANK, num_candidates=3, min_passing=4, max_candidates=7)
    result = sampler.generate(condition(), FRAMES)
    assert result.metrics.num_samples == 7  # rounds 3 + 3 + 1, never past the budget
    assert [a.shape[0] for a in sampler.denoiser.audio_seen] == [3, 3, 1]


def test_adaptive_plan_is_validated() -> None:
    assert plan(SamplingConfig(num_candidates=16)).min_passing is None
    assert plan(SamplingConfig(max_candidates=32)).min_passing == 1
    with pytest.raises(ConfigError, match="min_passing <= max_candidates"):
        plan(SamplingConfig(min_passing=9, max_candidates=4))


def all_failing() -> list[np.ndarray]:
    return [incoherent_velocity(3.0, 0), non_finite(1), jerky(2), incoherent_velocity(1.5, 3)]


def test_all_fail_is_reported_plainly_and_returns_the_least_bad() -> None:
    result = make_sampler(all_failing(), num_candidates=4).generate(condition(), FRAMES)
    m = result.metrics
    assert not result.best.sanity.passed and not m.selected_passed
    assert result.best.index == 2  # jerky: two checks, least excess
    status, message = result.verdict
    assert status == "no_candidate_passed"
    assert "none of the 4 candidates passed" in message and "marked failed" in message
    assert (m.sanity_pass_rate, m.best_score, m.mean_score) == (0.0, 0.0, 0.0)
    numbers = [m.num_samples, m.diffusion_time_s, m.validation_time_s, m.total_time_s]
    assert all(np.isfinite(numbers))
    json.dumps(jsonable(m.__dict__), allow_nan=False)  # strict JSON, no NaN anywhere


def test_refinement_can_rescue_an_all_failing_draw() -> None:
    bank = [incoherent_velocity(1.5, 0), non_finite(1)]
    result = make_sampler(bank, num_candidates=2, refine=True).generate(condition(), FRAMES)
    m = result.metrics
    assert result.best.index == 0 and result.best.sanity.passed and m.selected_passed
    assert m.sanity_pass_rate == 0.0  # before refinement
    assert result.verdict.status == "rescued_by_refinement"
    assert result.refinement is not None and result.refinement.accepted and m.best_score > 0
    assert m.refined_fraction == 1.0 and result.refined
    assert not result.candidates[0].sanity.passed  # the candidate list is as drawn


def test_a_passing_top_candidate_is_returned_as_drawn_unless_refine_when_always() -> None:
    drawn = make_sampler(BANK, refine=True).generate(condition(), FRAMES)
    assert drawn.best.index == 3 and drawn.best.sanity.passed
    np.testing.assert_array_equal(drawn.best.motion, drawn.candidates[0].motion)
    assert drawn.refinement is None and not drawn.refined
    assert drawn.metrics.refined_fraction == 0.0 and drawn.metrics.refinement_time_s == 0.0
    assert drawn.verdict.status == "ok"
    polished = make_sampler(BANK, refine=True, refine_when="always").generate(condition(), FRAMES)
    assert polished.refinement is not None  # the passing top candidate went through refinement
    assert polished.metrics.refinement_time_s > 0.0


def test_a_short_phrase_is_drawn_on_a_proportionally_shorter_grid() -> None:
    loaded = load_model(BUNDLED_MODEL)
    sampler = SpeculativeSampler.from_model(loaded)
    grid, audio = loaded.settings.data.target_frames, loaded.settings.audio
    full = audio.bars_per_phrase * audio.beats_per_bar * 60 / 120.0 * sampler.fps  # at 120 bpm
    assert sampler.draw_frames(round(full), 120.0) == grid  # a full phrase: the model's grid
    assert sampler.draw_frames(round(2 * full), 120.0) == grid  # never longer than it
    quarter = sampler.draw_frames(round(full / 4), 120.0)  # a lead-in of a quarter phrase
    assert quarter == grid // 4 and quarter % 4 == 0
    assert sampler.draw_frames(round(full / 4) + 1, 120.0) == grid // 4 + 4  # rounded up
    assert sampler.draw_frames(2, 120.0) == 16  # at least the shortest phrase
    assert sampler.draw_frames(round(full / 4)) == grid  # no tempo: the model's grid
    native = load_settings(sampling={"frame_grid": "native"})
    assert SpeculativeSampler.from_model(loaded, native).draw_frames(37, 120.0) == 37


def test_condition_width_is_checked() -> None:
    cond = condition()
    narrow = type(cond)(
        cond.features[:, :100], cond.fps, cond.tempo, cond.beat_times, cond.bar_times
    )
    with pytest.raises(ValueError, match="audio width"):
        make_sampler(BANK).generate(narrow, FRAMES)


def test_diffusion_clip_value_reaches_the_sampler() -> None:
    """``diffusion.clip_value`` in the user's settings bounds what the bundled model draws."""
    loaded = load_model(BUNDLED_MODEL)
    width = loaded.settings.unet.audio_channels
    audio = torch.randn(1, width, 64, generator=torch.Generator().manual_seed(0))
    channels = range(MotionDim.CHANNELS)
    bounded = {*channels[MotionDim.QUATERNION], MotionDim.PHASE}  # by their own sanity ranges
    free = [c for c in channels if c not in bounded]

    def largest(settings) -> float:
        sampler = SpeculativeSampler.from_model(loaded, settings)
        # The clamp alone: with the contract projection after it, derived channels (velocity,
        # acceleration, angular velocity, curvature) follow their clamped primaries.
        cfg = sampler.sampling.model_copy(update={"steps": 6, "project_x0": False})
        return float(np.abs(sampler.draw(audio, None, [0, 1], 64, cfg)[..., free]).max())

    assert largest(None) > 1.5  # unclamped by 1.0, the sanity bound (19) is far away
    assert largest(load_settings(diffusion={"clip_value": 1.0})) <= 1.0


def test_projection_off_is_the_clamp_only_sampler_bit_for_bit() -> None:
    """``sampling.project_x0 = false`` draws exactly what the sampler drew before the in-loop
    projection existed: ``GaussianDiffusion.sample`` with the x0 clamp as its only hook."""
    loaded = load_model(BUNDLED_MODEL)
    sampler = SpeculativeSampler.from_model(loaded)
    width = loaded.settings.unet.audio_channels
    audio = torch.randn(1, width, 64, generator=torch.Generator().manual_seed(1))
    cfg = sampler.sampling.model_copy(update={"steps": 5, "project_x0": False})
    drawn = sampler.draw(audio, None, [0, 1], 64, cfg, tempo=120.0)
    before = loaded.diffusion.sample(
        sampler.denoiser,
        (2, MotionDim.CHANNELS, 64),
        audio=audio,
        generators=[torch.Generator().manual_seed(s) for s in (0, 1)],
        steps=5,
        eta=cfg.eta,
        guidance_scale=sampling_scales(cfg),
        clip=sampler.clip,
        precision=sampler.precision,
    )
    physical = loaded.normalizer.denormalize_motion(before.float()).numpy().transpose(0, 2, 1)
    assert np.array_equal(drawn, physical)
    projected = sampler.draw(audio, None, [0, 1], 64, cfg.model_copy(update={"project_x0": True}))
    assert not np.array_equal(projected, drawn)  # the setting does reach the loop


def test_the_drawn_phase_wraps_on_the_music_beats() -> None:
    """With ``sampling.beat_phase`` (the default) every candidate's phase channel is the
    music's beat phase: it wraps on the first output frame at or after each beat of the
    condition (here beats 0.1 s after every 0.5 s grid point); off, it is the model's own."""
    loaded = load_model(BUNDLED_MODEL)
    sampler = SpeculativeSampler.from_model(loaded)
    base = condition(4.0)
    beats = base.beat_times + 0.1
    shifted = AudioCondition(base.features, base.fps, base.tempo, beats, base.bar_times)
    frames = 120
    cfg = sampler.sampling.model_copy(update={"steps": 4, "num_candidates": 2, "return_all": True})
    result = sampler.generate(shifted, frames, cfg)
    expected = np.ceil(beats[beats < (frames - 1) / sampler.fps] * sampler.fps - 1e-9)
    for candidate in result.candidates:
        phase = candidate.motion[:, MotionDim.PHASE]
        np.testing.assert_array_equal(np.flatnonzero(np.diff(phase) < -0.5) + 1, expected)
    own = sampler.generate(shifted, frames, cfg.model_copy(update={"beat_phase": False}))
    phase = own.candidates[0].motion[:, MotionDim.PHASE]
    assert not np.array_equal(np.flatnonzero(np.diff(phase) < -0.5) + 1, expected)
