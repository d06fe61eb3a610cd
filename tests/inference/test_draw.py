"""The round loop (inference/draw.py): jobs drawn together are each what they are drawn alone,
in any split of calls; a job leaves when its plan is done; rounds end where they are asked to;
the seed rule. With the tiny model trained on the built-in corpus (real denoiser, diffusion,
projection and checks) and the stub model for the plan (its rows pass or fail by design)."""

from __future__ import annotations

import numpy as np
from inference_fixtures import FPS, condition
from stub_model import incoherent_velocity, make_sampler, shifted_accents
from test_song_batch import analysis

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import load_settings
from cc_motiongen.data.condition import song_condition
from cc_motiongen.inference.draw import (
    DrawJob,
    Rounds,
    draw_jobs,
    phrase_sampling,
    phrase_seed,
    round_ends,
    round_seeds,
)
from cc_motiongen.inference.inpaint import seam_inpaint
from cc_motiongen.inference.plan import Plan
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.types import MotionDim
from tiny_model import TinyRun


def tiny_sampler(tiny_run: TinyRun) -> SpeculativeSampler:
    settings = load_settings(sampling={"steps": 3, "num_candidates": 2})
    return SpeculativeSampler.from_model(load_model(tiny_run.model), settings)


def test_jobs_drawn_together_are_each_drawn_alone(tiny_run: TinyRun) -> None:
    """Three inpainted jobs of one span: in one call, in calls of one job, and each alone, their
    candidates agree; the time of a call is shared and each job's checks are its own."""
    sampler, song = tiny_sampler(tiny_run), analysis()
    frames, rounds = 40, Rounds((2,))
    jobs = []
    for k, (seed, start) in enumerate(((3, 0.0), (9, 3.0), (5, 6.0))):
        cond = song_condition(song, (start, start + frames / FPS))
        block = np.random.default_rng(k).normal(size=(4, MotionDim.CHANNELS)).astype(np.float32)
        inpaint = seam_inpaint(
            sampler, frames, block, block[::-1].copy(), frames - 4, tempo=song.tempo
        )
        jobs.append(DrawJob(cond, frames, seed, inpaint))
    together = draw_jobs(sampler, jobs, sampler.sampling, rounds, max_rows=64)
    chunked = draw_jobs(sampler, jobs, sampler.sampling, rounds, max_rows=3)
    for job, drawn, again in zip(jobs, together, chunked, strict=True):
        alone = draw_jobs(sampler, [job], sampler.sampling, rounds, max_rows=64)[0]
        assert drawn.motions.shape == (2, frames, MotionDim.CHANNELS)
        assert drawn.seeds == [job.seed, job.seed + 1] and drawn.ends == (2,)
        assert drawn.draw_s[0] > 0 and drawn.check_s[0] > 0
        assert [r.passed for r in drawn.reports] == [r.passed for r in alone.reports]
        np.testing.assert_allclose(drawn.motions, alone.motions, atol=1e-4)
        np.testing.assert_allclose(again.motions, alone.motions, atol=1e-4)


def test_a_longer_span_is_cut_back_to_the_own_frames(tiny_run: TinyRun) -> None:
    """A job drawn over a longer span is checked on its own frames: its candidates are the
    span's first frames."""
    sampler, song = tiny_sampler(tiny_run), analysis()
    own = song_condition(song, (0.0, 40 / FPS))
    over = song_condition(song, (0.0, 42 / FPS))
    cut = DrawJob(own, 40, 4, span=42, drawn=over)
    full = DrawJob(over, 42, 4)
    rounds = Rounds((2,))
    a, b = draw_jobs(sampler, [cut, full], sampler.sampling, rounds, max_rows=64)
    assert a.motions.shape[1] == 40 and b.motions.shape[1] == 42
    np.testing.assert_allclose(a.motions, b.motions[:, :40], atol=1e-4)


def test_a_job_leaves_when_its_plan_is_done() -> None:
    """min_passing 1, one candidate per round: the stub hands out its rows call by call, so
    the first job passes in round 1 and leaves; the second draws alone until its third."""
    good, bad = (lambda k: shifted_accents(0, k)), (lambda k: incoherent_velocity(1.5, k))
    sampler = make_sampler([good(0), bad(1), bad(2), good(3), bad(4)])
    jobs = [DrawJob(condition(), 120, 10), DrawJob(condition(seed=1), 120, 20)]
    rounds = Rounds.of(Plan(round_size=1, budget=5, min_passing=1))
    assert rounds.ends == (1, 2, 3, 4, 5)
    first, second = draw_jobs(sampler, jobs, sampler.sampling, rounds, max_rows=8)
    assert first.seeds == [10] and first.ends == (1,) and first.reports[0].passed
    assert second.seeds == [20, 21, 22] and second.ends == (1, 2, 3)
    assert [r.passed for r in second.reports] == [False, False, True]
    assert len(second.draw_s) == len(second.check_s) == 3
    assert second.seconds_for(2) < second.seconds_for(3)


def test_round_ends_split_at_every_count_and_at_the_batch_size() -> None:
    assert round_ends([16, 1, 4], 16) == [1, 4, 16]
    assert round_ends([40], 16) == [16, 32, 40]
    assert round_ends([1, 40], 16) == [1, 17, 33, 40]
    assert Rounds.of(Plan(4, 10, None)).ends == (4, 8, 10)


def test_the_seed_rule() -> None:
    """Candidate k of a job draws seed + k; phrase i of a song starts at seed + 1000 i."""
    assert round_seeds(7, 2, 5) == [9, 10, 11]
    assert phrase_seed(7, 0) == 7 and phrase_seed(7, 3) == 3007
    sampling = load_settings(sampling={"seed": 5}).sampling
    assert phrase_sampling(sampling, 2).seed == 2005 and sampling.seed == 5
