"""The evaluation grid against the system it measures: a cell is what ``generate`` returns.

Real model (the bundled one), real corpus phrases, real selection: a grid cell must reproduce
``SpeculativeSampler.generate`` on the same seed, the ablations must do what they claim, and the
draws shared between candidate counts must not change a sample.
"""

from __future__ import annotations

import numpy as np
import pytest

from cc_motiongen.checkpoint.exported import LoadedModel
from cc_motiongen.config import Settings
from cc_motiongen.errors import ConfigError, DataError
from cc_motiongen.evaluation.cells import Cell, Selectors, scaled_sanity
from cc_motiongen.evaluation.draws import draw_phrases
from cc_motiongen.evaluation.evaluate import Grid, all_cells, base_cell
from cc_motiongen.evaluation.runner import mismatched
from cc_motiongen.evaluation.sets import EvalPhrase, data_set, pick_round_robin
from cc_motiongen.inference.draw import Drawn
from cc_motiongen.inference.generation import sampling_with
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.types import MotionDim


@pytest.fixture(scope="module")
def phrase(corpus, settings: Settings, bundled: LoadedModel) -> EvalPhrase:
    eset = data_set(corpus, settings, bundled.settings.motion.fps, max_phrases=None)
    return max(eset.phrases, key=lambda p: p.frames)  # a full phrase, not a lead-in


def test_a_grid_cell_is_what_generate_returns(phrase, settings, bundled) -> None:
    sampling = sampling_with(settings.sampling, num_candidates=4, steps=4, seed=11)
    selectors = Selectors(bundled, settings)
    draws = draw_phrases(selectors.shipped, [phrase], [4], sampling, phrase_batch=64)
    out = selectors.outcome(Cell(4, 4, sampling.guidance_scale), draws[0], phrase, seed=0)
    fresh = SpeculativeSampler.from_model(bundled, settings)
    ref = fresh.generate(phrase.condition, phrase.frames, sampling)
    assert np.array_equal(out.motion, ref.best.motion)
    assert out.passed == ref.best.sanity.passed and out.refined == ref.refined
    assert [r.passed for r in out.raw] == [r.passed for r in draws[0].reports]


def test_shared_draws_give_each_count_the_samples_generate_draws(phrase, settings, bundled):
    """Counts {1, 4} draw rounds of 1 and 3; the first 4 are generate's 4 (bitwise here)."""
    sampling = sampling_with(settings.sampling, num_candidates=4, steps=3, seed=5)
    sampler = SpeculativeSampler.from_model(bundled, settings)
    shared = draw_phrases(sampler, [phrase, phrase], [1, 4], sampling, phrase_batch=64)[1]
    alone = draw_phrases(sampler, [phrase], [4], sampling, phrase_batch=64)[0]
    assert shared.ends == (1, 4) and alone.ends == (4,)
    np.testing.assert_allclose(shared.motions, alone.motions, atol=1e-5)
    assert shared.seconds_for(1) < shared.seconds_for(4)


def test_no_sanity_returns_the_highest_scoring_candidate_whatever_its_checks(
    phrase, settings, bundled
) -> None:
    """The most musical candidate, copied with quaternions 10 % too long (fails
    quaternion_norm, scores the same), is put first: no-sanity returns the failing copy."""
    sampling = sampling_with(settings.sampling, num_candidates=6, steps=3, seed=2)
    selectors = Selectors(bundled, settings)
    drawn = draw_phrases(selectors.shipped, [phrase], [6], sampling, phrase_batch=64)[0]
    sampler = selectors.shipped
    scores = sampler.assessor.scorer.score_batch(drawn.motions, sampler.fps, phrase.condition)
    top = drawn.motions[int(np.argmax([s.total for s in scores]))]
    broken = top.copy()
    broken[:, MotionDim.QUATERNION] *= 1.1
    motions = np.concatenate([broken[None], drawn.motions])
    reports = sampler.assessor.check(motions, phrase.condition)
    assert not reports[0].passed and "quaternion_norm" in reports[0].failed
    draws = Drawn(motions, list(range(7)), reports, (7,), (0.0,), (0.0,))
    out = selectors.outcome(Cell(7, 3, 2.5, "no-sanity"), draws, phrase, seed=0)
    rescored = sampler.assessor.scorer.score_batch(motions, sampler.fps, phrase.condition)
    assert rescored[0].total == max(s.total for s in rescored)
    assert np.array_equal(out.motion, broken) and not out.passed and not out.refined
    shipped = selectors.outcome(Cell(7, 3, 2.5, "no-refinement"), draws, phrase, seed=0)
    assert shipped.passed and not np.array_equal(shipped.motion, broken)


def test_no_refinement_returns_a_drawn_candidate(phrase, settings, bundled) -> None:
    sampling = sampling_with(settings.sampling, num_candidates=3, steps=3, seed=8)
    selectors = Selectors(bundled, settings)
    draws = draw_phrases(selectors.shipped, [phrase], [3], sampling, phrase_batch=64)[0]
    out = selectors.outcome(Cell(3, 3, 2.5, "no-refinement"), draws, phrase, seed=0)
    assert not out.refined
    assert any(np.array_equal(out.motion, m) for m in draws.motions)


def test_scaled_thresholds_scale_thresholds_only(settings) -> None:
    tight = scaled_sanity(settings.sanity, 0.75)
    assert tight.jerk_max == pytest.approx(0.75 * settings.sanity.jerk_max)
    assert tight.velocity_rel_tol == pytest.approx(0.75 * settings.sanity.velocity_rel_tol)
    for kept in ("jerk_quantile", "phase_wrap_min", "coherence_floor", "check_acceleration"):
        assert getattr(tight, kept) == getattr(settings.sanity, kept)


def test_grid_parsing_and_cells(settings) -> None:
    grid = Grid.parse("1,4x10,50x0,2.5")
    assert grid == Grid((1, 4), (10, 50), (0.0, 2.5))
    base = base_cell(grid, settings)
    assert (base.candidates, base.steps, base.guidance) == (4, 50, 2.5)
    cells = all_cells(grid, ["no-sanity", "guidance-0"], base)
    assert len(cells) == 8 + 2 and cells[-1].draw_key == (50, 0.0)
    for bad in ("1,4x10", "axbxc", "0x10x2", "1x10x-1"):
        with pytest.raises(ConfigError, match="--grid"):
            Grid.parse(bad)
    with pytest.raises(ConfigError, match="--ablations"):
        all_cells(grid, ["no-attention"], base)


def test_mismatched_music_comes_from_another_track(phrase) -> None:
    a = EvalPhrase("a/0", "a", phrase.condition, 16, None)
    b = EvalPhrase("b/0", "b", phrase.condition, 16, None)
    a1 = EvalPhrase("a/1", "a", phrase.condition, 16, None)
    assert mismatched([a, a1, b]) == [2, 2, 0]
    assert mismatched([a, a1]) == [1, 0]
    assert mismatched([a]) == [None]


def test_round_robin_spreads_over_groups() -> None:
    groups = {"b": [1, 2, 3], "a": [10, 20]}
    assert pick_round_robin(groups, None) == [10, 1, 20, 2, 3]
    assert pick_round_robin(groups, 3) == [10, 1, 20]


def test_a_root_without_motion_is_one_clear_error(tmp_path, settings) -> None:
    with pytest.raises(DataError, match="no phrase with ground-truth motion") as info:
        data_set(tmp_path, settings, 30.0, None)
    assert str(tmp_path) in str(info.value)
