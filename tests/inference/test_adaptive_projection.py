"""Refinement as the exception: with the in-loop projection, the adaptive mode stops early
because raw candidates of the bundled model pass.

Real music (a loop of ../shared/data), the bundled model, ``min_passing = 1`` in rounds of 4:
with the projection the first rounds already hold a passing candidate, so far fewer than the
budget are drawn and the returned motion is returned as drawn, unrefined; without it none
passes and the whole budget is drawn.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import load_settings
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.inference.generation import BUNDLED_MODEL
from cc_motiongen.inference.sampler import SpeculativeSampler

LOOP = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "loops" / "loop_garzul.flac"
BUDGET = 12


def generate(project: bool):
    if not LOOP.is_file():
        pytest.skip(f"{LOOP} is absent")
    sampling = {"min_passing": 1, "max_candidates": BUDGET, "max_batch": 4, "project_x0": project}
    settings = load_settings(sampling=sampling)
    song = analyze_audio(LOOP, settings.audio, progress=False)
    span = max(song.phrases, key=lambda p: p.end_time - p.start_time)
    sampler = SpeculativeSampler.from_model(load_model(BUNDLED_MODEL), settings)
    frames = round((span.end_time - span.start_time) * sampler.fps)
    return sampler.generate(song_condition(song, (span.start_time, span.end_time)), frames)


def test_adaptive_mode_stops_early_with_the_projection() -> None:
    result = generate(project=True)
    assert result.metrics.raw_passed >= 1
    assert result.metrics.num_samples < BUDGET  # stopped before the budget
    assert result.best.sanity.passed
    # refine.when "failing" (the default): a passing candidate is returned as drawn
    assert result.refinement is None and not result.refined
    assert result.metrics.refinement_time_s == 0.0


def test_without_the_projection_the_whole_budget_is_drawn() -> None:
    result = generate(project=False)
    assert result.metrics.raw_passed == 0 and result.metrics.num_samples == BUDGET
