"""Drawing the candidates of a grid once, for every candidate count at the same time.

Candidate ``k`` of a phrase is drawn with its own generator seeded ``sampling.seed + k`` (the
round loop's seed rule, ``inference/draw.py``, as ``SpeculativeSampler.generate`` draws it), so
the first ``N`` candidates of a draw of ``M >= N`` are exactly the candidates ``generate`` would
draw for ``N``. A grid over candidate counts {1, 4, 16} therefore draws 16 per phrase, in rounds
that end at every count (1, then 3, then 12, each split at ``sampling.max_batch``), and times the
rounds: the draw time of the cell with ``N`` candidates is the time of the rounds up to ``N``, as
a generation of ``N`` would spend it.

Phrases with the same frames and tempo (the in-loop contract projection depends on both; the
full phrases of a track share them) are drawn in one batch per round, each row with its phrase's
audio, ``phrase_batch`` rows at most; each phrase is charged its share of the batch's time. Rows
are independent (one generator each), so batching changes no sample.
"""

from __future__ import annotations

from cc_motiongen.config import SamplingConfig
from cc_motiongen.evaluation.sets import EvalPhrase
from cc_motiongen.inference.draw import DrawJob, Drawn, Rounds, draw_jobs, round_ends
from cc_motiongen.inference.sampler import SpeculativeSampler


def draw_phrases(
    sampler: SpeculativeSampler,
    phrases: list[EvalPhrase],
    counts: list[int],
    sampling: SamplingConfig,
    phrase_batch: int,
) -> list[Drawn]:
    """The candidates of every phrase for the largest of ``counts``, at ``sampling``'s steps,
    guidance and seed; rounds end at every count (see the module docstring). Phrases are
    batched with the others of the same draw grid."""
    jobs = [DrawJob(p.condition, p.frames, sampling.seed) for p in phrases]
    rounds = Rounds(tuple(round_ends(counts, sampling.max_batch)))
    return draw_jobs(sampler, jobs, sampling, rounds, phrase_batch)
