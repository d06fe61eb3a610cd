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
in one group. The segments are drawn by the round loop (``inference/draw.py``) with the
sampler's plan (``inference/plan.py``), per phrase: candidate ``k`` of phrase ``i`` has seed
``seed + 1000 i + k`` as in order, and a phrase leaves the batch as soon as its plan is done
(``min_passing`` passed, or its budget drawn). A round's rows (phrases x candidates) go in calls
of at most ``max_batch *`` :data:`PHRASES_PER_CALL` rows, each phrase charged its share.
Selection per phrase is :meth:`SpeculativeSampler.select`, unchanged.

A model with history context (``ContextDenoiser``) needs the phrases before each phrase as its
history, so ``song.song_schedule`` keeps it in order whatever ``sampling.song_schedule`` says.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cc_motiongen.config import SamplingConfig
from cc_motiongen.data.condition import song_condition
from cc_motiongen.data.features import SongAnalysis
from cc_motiongen.data.floor_frame import frame_at, from_floor, in_own_floor
from cc_motiongen.inference.draw import (
    DrawJob,
    Drawn,
    Rounds,
    draw_jobs,
    phrase_sampling,
    phrase_seed,
)
from cc_motiongen.inference.inpaint import seam_inpaint
from cc_motiongen.inference.plan import plan
from cc_motiongen.inference.sampler import MIN_FRAMES, SpeculativeSampler
from cc_motiongen.results import GenerationResult

PAD_FRAMES = 2  # a segment is drawn at most this many frames longer, to share a group's span
PHRASES_PER_CALL = 4  # a batched call draws at most max_batch * this rows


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


def draw_segments(
    sampler: SpeculativeSampler,
    analysis: SongAnalysis,
    sampling: SamplingConfig,
    segments: list[Segment],
) -> list[GenerationResult]:
    """The result of every segment (in order): drawn in groups of one span, selected alone."""
    inpainted = [s.left is not None or s.right is not None for s in segments]
    order: list[int] = []  # the segments by group: not inpainted first, longest span first
    jobs: list[DrawJob] = []
    for flag in sorted(set(inpainted)):
        members = [k for k, f in enumerate(inpainted) if f == flag]
        for span, group in span_groups([segments[k].frames for k in members]):
            order += [members[g] for g in group]
            jobs += [_job(sampler, analysis, sampling, segments[members[g]], span) for g in group]
    rows = sampling.max_batch * PHRASES_PER_CALL
    drawn = draw_jobs(sampler, jobs, sampling, Rounds.of(plan(sampling)), rows)
    results = {
        k: _select(sampler, segments[k], job, d, sampling)
        for k, job, d in zip(order, jobs, drawn, strict=True)
    }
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
) -> DrawJob:
    """A segment's job: its audio and inpainting over ``span >= segment.frames`` output frames,
    its checks and selection over its own."""
    fps = sampler.fps
    start = (segment.first - segment.before) / fps
    drawn = song_condition(analysis, (start, start + span / fps))
    own = song_condition(analysis, (start, start + segment.frames / fps))
    inpaint = seam_inpaint(
        sampler,
        span,
        segment.left,
        segment.right,
        segment.before + segment.length,
        tempo=drawn.tempo,
    )
    seed = phrase_seed(sampling.seed, segment.index)
    return DrawJob(own, segment.frames, seed, inpaint, span, drawn)


def _select(
    sampler: SpeculativeSampler,
    segment: Segment,
    job: DrawJob,
    drawn: Drawn,
    sampling: SamplingConfig,
) -> GenerationResult:
    """:meth:`SpeculativeSampler.select` on the segment's candidates, its drawing time carried."""
    timer = drawn.timer()
    spent = timer["diffusion"] + timer["validation"]
    return sampler.select(
        drawn.motions,
        drawn.seeds,
        drawn.reports,
        job.condition,
        phrase_sampling(sampling, segment.index),
        timer=timer,
        start=time.perf_counter() - spent,
    )
