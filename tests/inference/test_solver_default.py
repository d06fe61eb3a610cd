"""The default solver at its default steps, and the documented fast setting (DPM-Solver++ 2M at
10 steps on trailing timesteps), draw candidates that pass as often as DDIM at 50 steps (issue
20, part 2): the bundled model, a small fixed set of phrases of real music (a loop of
../shared/data), the raw sanity pass rate of the drawn candidates. Not a timing."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import SamplingConfig, load_settings
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import analyze_audio
from cc_motiongen.inference.draw import draw_round
from cc_motiongen.inference.generation import BUNDLED_MODEL
from cc_motiongen.inference.sampler import SpeculativeSampler

LOOP = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "loops" / "loop_garzul.flac"
PHRASES, CANDIDATES = 2, 8
Z95 = 1.959964


def wilson_low(passed: int, n: int) -> float:
    """Lower end of the Wilson 95 % interval of a pass rate ``passed / n``."""
    p = passed / n
    centre = p + Z95**2 / (2 * n)
    spread = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n))
    return (centre - spread) / (1 + Z95**2 / n)


def raw_passes(sampler: SpeculativeSampler, song, cfg: SamplingConfig) -> int:
    """Candidates of the fixed phrases that pass the sanity checks as drawn."""
    spans = sorted(song.phrases, key=lambda p: p.start_time)[:PHRASES]
    passed = 0
    for span in spans:
        condition = song_condition(song, (span.start_time, span.end_time))
        frames = round((span.end_time - span.start_time) * sampler.fps)
        audio, context = sampler.condition_tensors(
            condition, sampler.draw_frames(frames, song.tempo)
        )
        seeds = list(range(CANDIDATES))
        batch = draw_round(sampler, audio, context, frames, condition.tempo, seeds, cfg)
        passed += sum(r.passed for r in sampler.assessor.check(batch, condition))
    return passed


FAST = {
    "sampling": {"solver": "dpmpp_2m", "steps": 10},
    "diffusion": {"timestep_spacing": "trailing"},
}


@pytest.mark.parametrize("overrides", [{}, FAST], ids=["default", "fast"])
def test_solver_setting_passes_within_the_interval_of_ddim_50(overrides: dict) -> None:
    if not LOOP.is_file():
        pytest.skip(f"{LOOP} is absent")
    settings = load_settings(**overrides)
    song = analyze_audio(LOOP, settings.audio, progress=False)
    model = load_model(BUNDLED_MODEL)
    sampler = SpeculativeSampler.from_model(model, settings)
    chosen = settings.sampling
    ddim_50 = load_settings().sampling.model_copy(update={"solver": "ddim", "steps": 50})
    n = PHRASES * CANDIDATES
    reference = raw_passes(SpeculativeSampler.from_model(model, load_settings()), song, ddim_50)
    got = reference if not overrides and chosen == ddim_50 else raw_passes(sampler, song, chosen)
    assert reference > 0  # the set is one where DDIM-50 passes: the comparison can fail
    assert got / n >= wilson_low(reference, n), (chosen.solver, chosen.steps, got, reference)


def test_timestep_spacing_is_the_models_unless_the_settings_set_it() -> None:
    model = load_model(BUNDLED_MODEL)
    assert model.diffusion.config.timestep_spacing == "leading"  # what the bundled model stores
    plain = SpeculativeSampler.from_model(model, load_settings())
    assert plain.diffusion is model.diffusion
    trailing = SpeculativeSampler.from_model(model, load_settings(**FAST))
    assert trailing.diffusion.config.timestep_spacing == "trailing"
    assert trailing.diffusion.config.schedule == model.diffusion.config.schedule
