"""Drawing the candidates of a grid once, for every candidate count at the same time.

Candidate ``k`` of a phrase is drawn with its own generator seeded ``sampling.seed + k`` (as
``SpeculativeSampler.generate`` draws it), so the first ``N`` candidates of a draw of ``M >= N``
are exactly the candidates ``generate`` would draw for ``N``. A grid over candidate counts
{1, 4, 16} therefore draws 16 per phrase, in rounds that end at every count (1, then 3, then 12,
each split at ``sampling.max_batch``), and times the rounds: the draw time of the cell with ``N``
candidates is the time of the rounds up to ``N``, as a generation of ``N`` would spend it.

Phrases with the same frames and tempo (the in-loop contract projection depends on both; the
full phrases of a track share them) are drawn in one batch per round, each row with its phrase's
audio, ``phrase_batch`` rows at most (``inference/batching.py``); each phrase is charged its share
of the batch's time. Rows are independent (one generator each), so batching changes no sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cc_motiongen.config import SamplingConfig
from cc_motiongen.evaluation.sets import EvalPhrase
from cc_motiongen.inference.batching import PhraseRows, draw_batched
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.types import SanityReport


@dataclass(frozen=True)
class PhraseDraws:
    """Every candidate drawn for one phrase at one (steps, guidance), with its checks."""

    motions: np.ndarray  # (M, frames, 25) physical
    seeds: list[int]
    reports: list[SanityReport]  # the sampler's checker, one per candidate
    ends: tuple[int, ...]  # candidate counts at which a round ended
    draw_s: tuple[float, ...]  # seconds of drawing and checking up to each end

    def seconds_for(self, count: int) -> float:
        """Draw + check time of the first ``count`` candidates (``count`` is a round end)."""
        return self.draw_s[self.ends.index(count)]


def round_ends(counts: list[int], max_batch: int) -> list[int]:
    """Candidate counts where a round ends: every requested count, and every ``max_batch``
    inside a span between two counts (as ``generate`` splits a draw of one count)."""
    ends, start = [], 0
    for count in sorted(set(counts)):
        while start + max_batch < count:
            start += max_batch
            ends.append(start)
        if count > start:
            ends.append(count)
            start = count
    return ends


def draw_phrases(
    sampler: SpeculativeSampler,
    phrases: list[EvalPhrase],
    counts: list[int],
    sampling: SamplingConfig,
    phrase_batch: int,
) -> list[PhraseDraws]:
    """The candidates of every phrase for the largest of ``counts``, at ``sampling``'s steps,
    guidance and seed; rounds end at every count (see the module docstring). Phrases are
    batched with the others of the same draw grid."""
    groups: dict[tuple[int, float | None], list[int]] = {}
    for i, phrase in enumerate(phrases):
        groups.setdefault((phrase.frames, phrase.condition.tempo), []).append(i)
    draws: dict[int, PhraseDraws] = {}
    for members in groups.values():
        group = [phrases[i] for i in members]
        done = _draw_group(sampler, group, counts, sampling, phrase_batch)
        draws.update(zip(members, done, strict=True))
    return [draws[i] for i in range(len(phrases))]


def _draw_group(
    sampler: SpeculativeSampler,
    phrases: list[EvalPhrase],
    counts: list[int],
    sampling: SamplingConfig,
    phrase_batch: int,
) -> list[PhraseDraws]:
    """:func:`draw_phrases` for phrases of equal frames and tempo."""
    ends = round_ends(counts, sampling.max_batch)
    frames, condition = phrases[0].frames, phrases[0].condition
    grid = sampler.draw_frames(frames, condition.tempo)
    audio = [sampler.condition_tensors(p.condition, grid)[0] for p in phrases]
    motions: list[list[np.ndarray]] = [[] for _ in phrases]
    reports: list[list[SanityReport]] = [[] for _ in phrases]
    clock = np.zeros((len(phrases), len(ends)))
    start = 0
    for r, end in enumerate(ends):
        seeds = [sampling.seed + k for k in range(start, end)]
        rows = [
            PhraseRows(a, seeds, beat_times=p.condition.beat_times)
            for a, p in zip(audio, phrases, strict=True)
        ]
        batches = draw_batched(sampler, rows, frames, condition, sampling, phrase_batch)
        for i, (drawn, shared) in enumerate(batches):
            tick = time.perf_counter()
            reports[i] += sampler.checker.check_batch(drawn, sampler.fps, condition.tempo)
            motions[i].append(drawn)
            clock[i, r] = shared + time.perf_counter() - tick
        start = end
    seeds_all = [sampling.seed + k for k in range(ends[-1])]
    return [
        PhraseDraws(
            np.concatenate(motions[i]),
            seeds_all,
            reports[i],
            tuple(ends),
            tuple(np.cumsum(clock[i]).tolist()),
        )
        for i in range(len(phrases))
    ]
