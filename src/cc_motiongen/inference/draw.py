"""The round loop: every drawing of candidates, for a phrase, a song's phrases and ``evaluate``.

A :class:`DrawJob` is one condition to draw candidates for: its condition (what the checks and
the selection read), its output frames and its first seed. :func:`draw_jobs` draws any number
of jobs round by round:

1. jobs are grouped by what one denoiser call must share: output frames drawn (hence the draw
   grid ``SpeculativeSampler.draw_frames``), tempo (the in-loop contract projection,
   ``SpeculativeSampler.x0_hook``, depends on both) and the kind of inpainting (none, or a mask
   of one width). A group is drawn in calls of at most ``max_rows`` rows (one job at least),
   each row with its job's audio, context and inpainting and its own generator;
2. each call draws by DDIM on the draw grid, resamples to the output frames and projects onto
   the latent contract again at the output rate, each row's phase on its job's beats where
   ``sampling.beat_phase`` asks for it (:func:`draw_round`);
3. each job's candidates are cut back to its own frames and sanity-checked; a call's time is
   shared by its jobs in proportion to their rows, and each job's checks are timed as its own;
4. the rounds end at the counts of :class:`Rounds` (:func:`round_ends`): a job leaves the batch
   when its plan is done (``min_passing`` passed, or the last count drawn).

The seed rule lives here alone: candidate ``k`` of a job is drawn with its own generator seeded
``job.seed + k`` (:func:`round_seeds`), and phrase ``i`` of a song starts at
``sampling.seed + 1000 i`` (:func:`phrase_seed`). Every row has its own generator and every other
operation of the denoiser is per row (``model/noise.py``), so a candidate is the same drawn alone
or among others, in any round split: the first ``N`` candidates of a draw of ``M >= N`` are the
candidates a draw of ``N`` makes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from cc_motiongen.config import SamplingConfig
from cc_motiongen.data.augment import resample_motion
from cc_motiongen.inference.plan import Plan
from cc_motiongen.inference.select import Assessor
from cc_motiongen.model.projection import Beats, ContractProjection
from cc_motiongen.types import AudioCondition, SanityReport

Inpaint = tuple[torch.Tensor, torch.Tensor]  # known (1, 25, G) normalised, mask (1, 1 or 25, G)
PHRASE_SEED_STRIDE = 1000  # phrase i of a song draws seeds seed + 1000 i + k


class Source(Protocol):
    """What the round loop draws with: a ``SpeculativeSampler`` (named by what it offers, as
    the sampler itself draws through this module)."""

    fps: float
    projection: ContractProjection
    assessor: Assessor

    def draw_frames(self, frames: int, tempo: float | None = None) -> int: ...

    def condition_tensors(
        self, condition: AudioCondition, frames: int
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]: ...

    def draw(
        self,
        audio: torch.Tensor | None,
        context: torch.Tensor | None,
        seeds: list[int],
        frames: int,
        cfg: SamplingConfig,
        inpaint: Inpaint | None = None,
        tempo: float | None = None,
        span_frames: int | None = None,
        beats: Beats | None = None,
    ) -> np.ndarray: ...

    def music_beats(self, cfg: SamplingConfig, *conditions: AudioCondition) -> Beats | None: ...


def phrase_seed(seed: int, index: int) -> int:
    """The first seed of phrase ``index`` of a song drawn from base ``seed``."""
    return seed + PHRASE_SEED_STRIDE * index


def phrase_sampling(sampling: SamplingConfig, index: int) -> SamplingConfig:
    """``sampling`` with phrase ``index``'s first seed, so the phrases of a song do not repeat."""
    return sampling.model_copy(update={"seed": phrase_seed(sampling.seed, index)})


def round_seeds(seed: int, start: int, end: int) -> list[int]:
    """The seeds of candidates ``start .. end - 1`` of a job whose first seed is ``seed``."""
    return [seed + k for k in range(start, end)]


def round_ends(counts: list[int], size: int) -> list[int]:
    """Candidate counts where a round ends: every requested count, and every ``size`` inside a
    span between two counts (a draw of one count is split in rounds of ``size``)."""
    ends, start = [], 0
    for count in sorted(set(counts)):
        while start + size < count:
            start += size
            ends.append(start)
        if count > start:
            ends.append(count)
            start = count
    return ends


@dataclass(frozen=True)
class Rounds:
    """Where the rounds end (candidate counts, increasing) and when a job leaves early."""

    ends: tuple[int, ...]
    min_passing: int | None = None  # a job is done once this many of its candidates passed

    @classmethod
    def of(cls, todo: Plan) -> Rounds:
        """The rounds of a drawing plan: ``round_size`` each up to the budget."""
        return cls(tuple(round_ends([todo.budget], todo.round_size)), todo.min_passing)


@dataclass(frozen=True)
class DrawJob:
    """One condition to draw candidates for: candidate ``k`` with seed ``seed + k``."""

    condition: AudioCondition  # over its own frames: what the checks and selection read
    frames: int  # output frames of its candidates
    seed: int
    inpaint: Inpaint | None = None  # on the draw grid of ``span``
    span: int | None = None  # output frames drawn (>= frames, cut back before the checks)
    drawn: AudioCondition | None = None  # the audio over ``span`` (None: ``condition``)

    @property
    def drawn_frames(self) -> int:
        return self.frames if self.span is None else self.span


@dataclass(frozen=True)
class Drawn:
    """Every candidate drawn for one job, with its checks and the time of each round."""

    motions: np.ndarray  # (n, frames, 25) physical
    seeds: list[int]
    reports: list[SanityReport]
    ends: tuple[int, ...]  # candidate counts at which its rounds ended
    draw_s: tuple[float, ...]  # per round: its share of the drawing time
    check_s: tuple[float, ...]  # per round: the time of its checks

    def timer(self) -> dict[str, float]:
        """The seconds a generation spends, by stage (``sampler.TIMER_KEYS``)."""
        return {"diffusion": sum(self.draw_s), "validation": sum(self.check_s), "refinement": 0.0}

    def seconds_for(self, count: int) -> float:
        """Draw + check time of the first ``count`` candidates (``count`` is a round end)."""
        last = self.ends.index(count) + 1
        return float(np.cumsum(np.add(self.draw_s, self.check_s))[last - 1])


@dataclass
class _Active:
    """A job being drawn: its tensors at the draw grid and what it drew so far."""

    job: DrawJob
    audio: torch.Tensor | None
    context: torch.Tensor | None
    motions: list[np.ndarray]
    reports: list[SanityReport]
    ends: list[int]
    draw_s: list[float]
    check_s: list[float]

    @property
    def count(self) -> int:
        return self.ends[-1] if self.ends else 0

    def done(self, rounds: Rounds) -> bool:
        passing = sum(r.passed for r in self.reports)
        enough = rounds.min_passing is not None and passing >= rounds.min_passing
        return enough or self.count >= rounds.ends[-1]

    def drawn(self) -> Drawn:
        return Drawn(
            np.concatenate(self.motions),
            round_seeds(self.job.seed, 0, self.count),
            self.reports,
            tuple(self.ends),
            tuple(self.draw_s),
            tuple(self.check_s),
        )


def draw_jobs(
    sampler: Source,
    jobs: list[DrawJob],
    cfg: SamplingConfig,
    rounds: Rounds,
    max_rows: int,
) -> list[Drawn]:
    """Every job's candidates, checks and round times (in the order of ``jobs``): drawn in
    groups of one span, tempo and kind of inpainting, round by round (module docstring)."""
    groups: dict[tuple[int, float | None, int | None], list[int]] = {}
    for i, job in enumerate(jobs):
        width = None if job.inpaint is None else int(job.inpaint[1].shape[1])
        groups.setdefault((job.drawn_frames, job.condition.tempo, width), []).append(i)
    drawn: dict[int, Drawn] = {}
    for (span, tempo, _), members in groups.items():
        grid = sampler.draw_frames(span, tempo)
        active = [_start(sampler, jobs[i], grid) for i in members]
        _draw_group(sampler, active, span, tempo, cfg, rounds, max_rows)
        drawn.update(zip(members, (a.drawn() for a in active), strict=True))
    return [drawn[i] for i in range(len(jobs))]


def _start(sampler: Source, job: DrawJob, grid: int) -> _Active:
    audio, context = sampler.condition_tensors(job.drawn or job.condition, grid)
    return _Active(job, audio, context, [], [], [], [], [])


def _draw_group(
    sampler: Source,
    jobs: list[_Active],
    span: int,
    tempo: float | None,
    cfg: SamplingConfig,
    rounds: Rounds,
    max_rows: int,
) -> None:
    """Round by round until every job is done; a done job leaves the batch."""
    active = list(jobs)
    for end in rounds.ends:
        if not active:
            return
        start = active[0].count  # the jobs of a group leave, they never fall behind
        per_call = max(1, max_rows // (end - start))
        for first in range(0, len(active), per_call):
            _call(sampler, active[first : first + per_call], start, end, span, tempo, cfg)
        active = [a for a in active if not a.done(rounds)]


def _call(
    sampler: Source,
    jobs: list[_Active],
    start: int,
    end: int,
    span: int,
    tempo: float | None,
    cfg: SamplingConfig,
) -> None:
    """Candidates ``start .. end - 1`` of every job in one denoiser call, then their checks."""
    n = end - start
    tick = time.perf_counter()
    audio = stack_rows([a.audio for a in jobs], n)
    context = stack_rows([a.context for a in jobs], n)
    inpaint = None
    if jobs[0].job.inpaint is not None:
        values = stack_rows([a.job.inpaint[0] for a in jobs if a.job.inpaint is not None], n)
        mask = stack_rows([a.job.inpaint[1] for a in jobs if a.job.inpaint is not None], n)
        assert values is not None and mask is not None
        inpaint = (values, mask)
    seeds = [s for a in jobs for s in round_seeds(a.job.seed, start, end)]
    beats = sampler.music_beats(cfg, *(a.job.drawn or a.job.condition for a in jobs))
    if beats is not None and len(jobs) > 1:  # one array per row
        beats = tuple(b for b in beats for _ in range(n))
    batch = draw_round(sampler, audio, context, span, tempo, seeds, cfg, inpaint, beats)
    share = (time.perf_counter() - tick) / len(jobs)
    for k, active in enumerate(jobs):
        tick = time.perf_counter()
        own = np.ascontiguousarray(batch[k * n : (k + 1) * n, : active.job.frames])
        active.reports += sampler.assessor.check(own, active.job.condition)
        active.motions.append(own)
        active.ends.append(end)
        active.draw_s.append(share)
        active.check_s.append(time.perf_counter() - tick)


def stack_rows(parts: list[torch.Tensor | None], repeats: int) -> torch.Tensor | None:
    """The rows of one call: one job's ``(1, ...)`` tensor as it is (the denoiser expands it
    over the candidates), several jobs' each repeated ``repeats`` times, ``(len * repeats,
    ...)``; None when any is None (no audio input, no context)."""
    if any(p is None for p in parts):
        return None
    present = [p for p in parts if p is not None]
    if len(present) == 1:
        return present[0]
    return torch.cat([p.expand(repeats, *p.shape[1:]) for p in present])


def draw_round(
    sampler: Source,
    audio: torch.Tensor | None,
    context: torch.Tensor | None,
    frames: int,
    tempo: float | None,
    seeds: list[int],
    cfg: SamplingConfig,
    inpaint: Inpaint | None = None,
    beats: Beats | None = None,
) -> np.ndarray:
    """Candidates for ``seeds``, physical ``(n, frames, 25)``: drawn on the draw grid
    (``audio``/``context`` from ``condition_tensors`` at that grid), resampled to ``frames``,
    then projected onto the contract again at the output rate; ``beats``: the rows' beat
    times for the phase channel (``SpeculativeSampler.music_beats``; None: the model's)."""
    grid = sampler.draw_frames(frames, tempo)
    batch = sampler.draw(audio, context, seeds, grid, cfg, inpaint, tempo, frames, beats)
    if grid != frames:
        batch = np.stack([resample_motion_frames(m, frames) for m in batch])
        if cfg.project_x0:  # the resampling spline is near the contract, not on it
            batch = sampler.projection.time_major(batch, sampler.fps, tempo, beats)
    return batch


def resample_motion_frames(motion: np.ndarray, frames: int) -> np.ndarray:
    """``(G, 25)`` motion spanning a phrase -> ``(frames, 25)`` over the same span, with the
    data layer's semantics-preserving interpolation (phase unwrapped, quaternions unit)."""
    grid = motion.shape[0]
    times = np.arange(frames) * (grid / frames)  # in grid frames, i.e. seconds at fps 1
    return resample_motion(motion, 1.0, times)
