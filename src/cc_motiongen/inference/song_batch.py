"""The phrases of a song drawn as batches: the two-pass schedule (docs/inference.md).

The in-order schedule (``inference/song.py``) draws phrase ``i`` after phrase ``i - 1`` because
its first ``sampling.overlap_frames`` frames are inpainted with that phrase's end. The two-pass
schedule keeps one inpainted side per seam and draws half the song at a time:

1. the even phrases (0, 2, 4, ...) are drawn together, none inpainted (each starts fresh);
2. the odd phrases are drawn together, each inpainted at both ends: its segment starts
   ``overlap`` frames early, fixed to the end of phrase ``i - 1`` (as in order), and, when phrase
   ``i + 1`` exists, runs ``overlap`` frames past its own end, fixed to that phrase's first frames.
   The piece it adds to the song is its own frames only, so every seam is inpainted from the odd
   side.

A model trained in the floor frame (``data.phrase_frame: floor``, ``data/floor_frame.py``) draws
every phrase in its floor frame, an odd one in that of its held frames, and the pieces are then
placed one after the other (:func:`placed`); it does not know where phrase ``i + 1`` will stand
before phrase ``i`` is drawn, so its odd phrases are inpainted at their start only, and an even
phrase begins at the pose where the odd one before it ended. A world model is drawn as above.

Within a pass, segments are drawn in groups of one output span (hence one draw grid and one
in-loop projection, ``SpeculativeSampler.x0_hook``; the tempo is the song's): a group takes every
segment at most :data:`PAD_FRAMES` shorter than its longest and draws them all at the longest
span (audio and, for inpainting, the grid over that span), then cuts each candidate back to its
own frames before the checks. So the full phrases of a song, a frame apart after rounding, fall
in one group. A group is drawn round by round with the sampler's plan (``inference/plan.py``),
per phrase: candidate ``k`` of phrase ``i`` has seed ``seed + 1000 i + k`` as in order, and a
phrase leaves the batch as soon as its plan is done (``min_passing`` passed, or its budget drawn).
A round's rows (phrases x candidates) go in calls of at most ``max_batch *``
:data:`PHRASES_PER_CALL` rows (``inference/batching.py``), each phrase charged its share.
Selection per phrase is :meth:`SpeculativeSampler.select`, unchanged.

A model with history context (``ContextDenoiser``) needs the phrases before each phrase as its
history, so :func:`song_schedule` keeps it in order whatever ``sampling.song_schedule`` says.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import torch

from cc_motiongen.config import SamplingConfig
from cc_motiongen.data.augment import resample_motion
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import SongAnalysis
from cc_motiongen.data.floor_frame import frame_at, from_floor, in_own_floor
from cc_motiongen.inference.batching import PhraseRows, draw_batched
from cc_motiongen.inference.plan import Plan, plan
from cc_motiongen.inference.sampler import MIN_FRAMES, TIMER_KEYS, SpeculativeSampler
from cc_motiongen.model.denoiser import ContextDenoiser
from cc_motiongen.results import GenerationResult
from cc_motiongen.types import AudioCondition, MotionDim, SanityReport

Schedule = Literal["two_pass", "in_order"]
PHRASE_SEED_STRIDE = 1000  # phrase i draws seeds seed + 1000 i + k
PAD_FRAMES = 2  # a segment is drawn at most this many frames longer, to share a group's span
PHRASES_PER_CALL = 4  # a batched call draws at most max_batch * this rows


def phrase_sampling(sampling: SamplingConfig, index: int) -> SamplingConfig:
    """Phrase ``index`` draws its own seeds (base + 1000 * index), so phrases do not repeat."""
    return sampling.model_copy(update={"seed": sampling.seed + PHRASE_SEED_STRIDE * index})


def song_schedule(sampler: SpeculativeSampler, sampling: SamplingConfig) -> Schedule:
    """The schedule that runs: ``sampling.song_schedule``, in order for a context model."""
    return "in_order" if isinstance(sampler.denoiser, ContextDenoiser) else sampling.song_schedule


def seam_inpaint(
    sampler: SpeculativeSampler,
    frames: int,
    left: np.ndarray | None,
    right: np.ndarray | None = None,
    right_at: int = 0,
    *,
    tempo: float | None,
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Known values ``(1, 25, G)`` normalised and mask ``(1, 1, G)`` on the draw grid
    ``G = sampler.draw_frames(frames, tempo)`` of a segment of ``frames`` output frames: its first
    ``len(left)`` frames are ``left`` (physical ``(L, 25)``: the previous phrase's end) and its
    frames ``right_at : right_at + len(right)`` are ``right`` (``(R, 25)``: the next phrase's
    start). None when neither is given. A block of output frames ``a .. b - 1`` covers the grid
    frames ``floor(a G / frames)`` to ``ceil((b - 1) G / frames)``, so its first and last frames
    are both held (grid times outside the block take its end values)."""
    blocks = [(at, b) for at, b in ((0, left), (right_at, right)) if b is not None and len(b)]
    if not blocks:
        return None
    grid = sampler.draw_frames(frames, tempo)
    values = np.zeros((grid, MotionDim.CHANNELS), dtype=np.float32)
    mask = np.zeros((1, 1, grid), dtype=np.float32)
    for at, block in blocks:
        # every grid frame from the block's first frame to its last, both held exactly (a
        # shorter block left the previous phrase's last frames out of the seam)
        g0 = math.floor(at * grid / frames)
        g1 = min(grid, math.ceil((at + len(block) - 1) * grid / frames) + 1)
        times = np.arange(g0, g1) * (frames / grid) - at  # in the block's output frames
        if len(block) >= 2:
            known = resample_motion(block, 1.0, np.clip(times, 0, len(block) - 1))
        else:
            known = np.repeat(block[-1:], g1 - g0, axis=0)
        values[g0:g1] = sampler.normalizer.normalize_motion(known)
        mask[..., g0:g1] = 1.0
    return torch.as_tensor(values.T[None].copy()), torch.as_tensor(mask)


@dataclass(frozen=True)
class Segment:
    """What phrase ``index`` is drawn over: its own ``length`` frames from song frame ``first``,
    after the fixed ``left`` frames and before the fixed ``right`` frames (physical ``(L, 25)``,
    ``(R, 25)``, or None)."""

    index: int
    first: int
    length: int
    left: np.ndarray | None = None
    right: np.ndarray | None = None

    @property
    def before(self) -> int:
        return 0 if self.left is None else len(self.left)

    @property
    def frames(self) -> int:
        """Output frames of its candidates: before + own + after, at least ``MIN_FRAMES``."""
        after = 0 if self.right is None else len(self.right)
        return max(self.before + self.length + after, MIN_FRAMES)

    def piece(self, motion: np.ndarray) -> np.ndarray:
        """Its own frames of a candidate ``(frames, 25)``: what it adds to the song."""
        return motion[self.before : self.before + self.length]


def draw_two_pass(
    sampler: SpeculativeSampler,
    analysis: SongAnalysis,
    sampling: SamplingConfig,
    ranges: list[tuple[int, int]],
) -> list[tuple[GenerationResult, np.ndarray]]:
    """Per phrase (song frames ``first:last`` of ``ranges``): its result and the frames it adds
    to the song, drawn by the two-pass schedule (module docstring)."""
    overlap = sampling.overlap_frames
    world = sampler.phrase_frame == "world"  # a floor-frame model: the next place is not known
    pieces: dict[int, np.ndarray] = {}
    results: dict[int, GenerationResult] = {}
    for parity in (0, 1):
        segments = []
        for i in range(parity, len(ranges), 2):
            first, last = ranges[i]
            left = right = None
            if parity and overlap:  # odd: the neighbours' pieces are drawn
                before = pieces[i - 1]
                left = before[len(before) - min(overlap, first, len(before)) :]
                left = left if world else in_own_floor(left)
                right = pieces[i + 1][:overlap] if i + 1 < len(ranges) and world else None
            segments.append(Segment(i, first, last - first, left, right))
        done = draw_segments(sampler, analysis, sampling, segments)
        for segment, result in zip(segments, done, strict=True):
            results[segment.index] = result
            pieces[segment.index] = segment.piece(result.best.motion)
    ordered = (
        [pieces[i] for i in range(len(ranges))] if world else placed(pieces, len(ranges), overlap)
    )
    return [(results[i], piece) for i, piece in enumerate(ordered)]


def placed(pieces: dict[int, np.ndarray], count: int, overlap: int) -> list[np.ndarray]:
    """The pieces, each drawn in its own floor frame (an odd one in that of its held frames),
    moved in order to where the song is: an odd piece after its held frames, an even one at the
    pose of the song's last frame (data/floor_frame.py)."""
    out: list[np.ndarray] = []
    for i in range(count):
        piece = pieces[i]
        if out:
            song = np.concatenate(out)
            held = min(overlap, len(song)) if i % 2 else 0
            frame = frame_at(song[-held:], 0) if held else frame_at(song, -1)
            piece = from_floor(piece, frame)
        out.append(piece)
    return out


@dataclass
class _Job:
    """One segment being drawn at its group's span: its tensors and what it drew so far."""

    segment: Segment
    condition: AudioCondition  # over its own frames (checks and selection)
    rows: PhraseRows  # audio and inpainting at the group's span; seeds filled per round
    base: int  # its first seed
    seeds: list[int] = field(default_factory=list)
    motions: list[np.ndarray] = field(default_factory=list)
    reports: list[SanityReport] = field(default_factory=list)
    timer: dict[str, float] = field(default_factory=lambda: dict.fromkeys(TIMER_KEYS, 0.0))

    def done(self, todo: Plan) -> bool:
        passing = sum(r.passed for r in self.reports)
        enough = todo.min_passing is not None and passing >= todo.min_passing
        return enough or len(self.seeds) >= todo.budget


def draw_segments(
    sampler: SpeculativeSampler,
    analysis: SongAnalysis,
    sampling: SamplingConfig,
    segments: list[Segment],
) -> list[GenerationResult]:
    """The result of every segment (in order): drawn in groups of one span, selected alone."""
    inpainted = [s.left is not None or s.right is not None for s in segments]
    results: dict[int, GenerationResult] = {}
    for flag in sorted(set(inpainted)):
        members = [k for k, f in enumerate(inpainted) if f == flag]
        spans = span_groups([segments[k].frames for k in members])
        for span, group in spans:
            jobs = [_job(sampler, analysis, sampling, segments[members[g]], span) for g in group]
            _draw_group(sampler, jobs, span, sampling)
            for g, job in zip(group, jobs, strict=True):
                results[members[g]] = _select(sampler, job, sampling)
    return [results[k] for k in range(len(segments))]


def span_groups(frames: list[int], pad: int = PAD_FRAMES) -> list[tuple[int, list[int]]]:
    """``(span, indices)`` of the groups drawn together: longest first, a group takes every
    segment at most ``pad`` frames shorter than its longest (``span``)."""
    groups: list[tuple[int, list[int]]] = []
    for k in sorted(range(len(frames)), key=lambda k: (-frames[k], k)):
        if groups and groups[-1][0] - frames[k] <= pad:
            groups[-1][1].append(k)
        else:
            groups.append((frames[k], [k]))
    return [(span, sorted(members)) for span, members in groups]


def _job(
    sampler: SpeculativeSampler,
    analysis: SongAnalysis,
    sampling: SamplingConfig,
    segment: Segment,
    span: int,
) -> _Job:
    """A segment's audio and inpainting over ``span >= segment.frames`` output frames."""
    fps = sampler.fps
    start = (segment.first - segment.before) / fps
    drawn = song_condition(analysis, (start, start + span / fps))
    own = song_condition(analysis, (start, start + segment.frames / fps))
    audio = sampler.condition_tensors(drawn, sampler.draw_frames(span, drawn.tempo))[0]
    inpaint = seam_inpaint(
        sampler,
        span,
        segment.left,
        segment.right,
        segment.before + segment.length,
        tempo=drawn.tempo,
    )
    base = phrase_sampling(sampling, segment.index).seed
    return _Job(segment, own, PhraseRows(audio, [], inpaint, drawn.beat_times), base)


def _draw_group(
    sampler: SpeculativeSampler, jobs: list[_Job], span: int, sampling: SamplingConfig
) -> None:
    """Rounds of batched drawing and per-phrase checks until every job's plan is done; a job
    whose plan is done leaves the batch."""
    todo = plan(sampling)
    active = list(jobs)
    while active:
        n = min(todo.round_size, todo.budget - len(active[0].seeds))
        rows = [
            replace(j.rows, seeds=[j.base + len(j.seeds) + k for k in range(n)]) for j in active
        ]
        cap = sampling.max_batch * PHRASES_PER_CALL
        drawn = draw_batched(sampler, rows, span, active[0].condition, sampling, cap)
        for job, row, (batch, share) in zip(active, rows, drawn, strict=True):
            tick = time.perf_counter()
            own = np.ascontiguousarray(batch[:, : job.segment.frames])
            job.reports += sampler.checker.check_batch(own, sampler.fps, job.condition.tempo)
            job.timer["diffusion"] += share
            job.timer["validation"] += time.perf_counter() - tick
            job.motions.append(own)
            job.seeds += row.seeds
        active = [j for j in active if not j.done(todo)]


def _select(sampler: SpeculativeSampler, job: _Job, sampling: SamplingConfig) -> GenerationResult:
    """:meth:`SpeculativeSampler.select` on the job's candidates, its drawing time carried."""
    spent = job.timer["diffusion"] + job.timer["validation"]
    return sampler.select(
        np.concatenate(job.motions),
        job.seeds,
        job.reports,
        job.condition,
        phrase_sampling(sampling, job.segment.index),
        timer=job.timer,
        start=time.perf_counter() - spent,
    )
