"""Several phrases' candidates drawn in one call of :meth:`SpeculativeSampler.draw_round`.

Each row carries its phrase's audio (and inpainting values and mask) and its own generator, so a
row draws the same sample alone or among others (``model/noise.py``: candidate k from generator k
only; every other operation of the denoiser is per row): batching changes which rows share a
denoiser call, not what they draw. Phrases drawn together must share the output frames, hence the
draw grid, and the tempo: the in-loop projection (``SpeculativeSampler.x0_hook``) depends on all
three. Either every phrase of a call is inpainted or none is (inpainting draws noise of its own
at every step, so a row without it would draw other noise beside inpainted rows).

Used by the two-pass song schedule (``inference/song_batch.py``) and by ``cc-motiongen evaluate``
(``evaluation/draws.py``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from cc_motiongen.config import SamplingConfig
from cc_motiongen.errors import ShapeError
from cc_motiongen.inference.sampler import SpeculativeSampler
from cc_motiongen.types import AudioCondition


@dataclass(frozen=True)
class PhraseRows:
    """One phrase's rows of a batched call: candidate ``k`` is drawn with ``seeds[k]``."""

    audio: torch.Tensor | None  # (1, D, G) normalised (condition_tensors at the draw grid G)
    seeds: list[int]
    inpaint: tuple[torch.Tensor, torch.Tensor] | None = None  # (1, 25, G), (1, 1 or 25, G)
    beat_times: np.ndarray | None = None  # (K,) s from the phrase's first frame (beat phase)


def stack_rows(parts: list[torch.Tensor | None], repeats: list[int]) -> torch.Tensor | None:
    """``(sum(repeats), ...)``: each ``(1, ...)`` part repeated ``repeats[i]`` times (None when
    the parts are None: a model without audio input)."""
    present = [p for p in parts if p is not None]
    if len(present) < len(parts):
        return None
    return torch.cat([p.expand(r, *p.shape[1:]) for p, r in zip(present, repeats, strict=True)])


def draw_batched(
    sampler: SpeculativeSampler,
    phrases: list[PhraseRows],
    frames: int,
    condition: AudioCondition,
    cfg: SamplingConfig,
    max_rows: int,
) -> list[tuple[np.ndarray, float]]:
    """Per phrase: its candidates, physical ``(len(seeds), frames, 25)``, and its share of the
    drawing time (s). Phrases go in calls of at most ``max_rows`` rows (one phrase at least);
    a call's time is shared by its phrases in proportion to their rows. ``condition`` is any of
    the phrases' (only its tempo is read)."""
    inpainted = {p.inpaint is not None for p in phrases}
    if len(inpainted) > 1:
        raise ShapeError(
            "phrases drawn in one call are all inpainted or none is",
            key="inpaint",
            expected="all or none",
            found=f"{sum(p.inpaint is not None for p in phrases)} of {len(phrases)}",
        )
    per_call = max(1, max_rows // max(len(p.seeds) for p in phrases))
    out: list[tuple[np.ndarray, float]] = []
    for first in range(0, len(phrases), per_call):
        chunk = phrases[first : first + per_call]
        counts = [len(p.seeds) for p in chunk]
        tick = time.perf_counter()
        audio = stack_rows([p.audio for p in chunk], counts)
        known = [p.inpaint for p in chunk if p.inpaint is not None]
        inpaint = None
        if known:
            values = stack_rows([v for v, _ in known], counts)
            mask = stack_rows([m for _, m in known], counts)
            assert values is not None and mask is not None
            inpaint = (values, mask)
        seeds = [seed for p in chunk for seed in p.seeds]
        beats = _row_beats(sampler, chunk, cfg)
        batch = sampler.draw_round(audio, None, condition, frames, seeds, cfg, inpaint, beats)
        elapsed = time.perf_counter() - tick
        ends = np.cumsum([0, *counts])
        for j, count in enumerate(counts):
            out.append((batch[ends[j] : ends[j + 1]], elapsed * count / len(seeds)))
    return out


def _row_beats(
    sampler: SpeculativeSampler, chunk: list[PhraseRows], cfg: SamplingConfig
) -> tuple[np.ndarray, ...] | None:
    """One beat-time array per row of ``chunk`` (a phrase without beats: none, its rows keep
    the model's phase), or None where the sampler gives the phase no beats."""
    none = np.zeros(0)
    if sampler.music_beats(cfg) is None:
        return None
    return tuple(none if p.beat_times is None else p.beat_times for p in chunk for _ in p.seeds)
