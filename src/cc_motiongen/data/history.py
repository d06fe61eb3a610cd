"""The phrase history a context model is conditioned on (docs/context.md).

For phrase ``i`` of a track the ContextTransformer sees:

* ``summaries (H, 2C)``: the previous phrases of the same track, most recent first (slot 0 is
  phrase ``i - 1``), at most ``unet.context_history`` of them, each summarised by
  :func:`phrase_summary` (per-channel mean and population std over time of the *normalised*
  motion, ``C = 25``); rows past ``count`` are zero padding. ``count == 0`` (the first phrase, a
  track of one phrase, context dropout) is the learned "none" token, never zeros that mean
  something;
* ``position (2,)``: ``[min(i, POSITION_SCALE) / POSITION_SCALE, start / song duration]``;
* ``bar_phase``: where in its bar the phrase starts, in [0, 1) (``has_bars`` False: unknown);
* ``style_id`` and ``section_id``: the track's style and the phrase's section label as ids of
  :data:`STYLES` and :data:`SECTIONS`, ``-1`` where the metadata has none (audio never has).

The same function builds it at training (ground-truth phrases, from the dataset) and at
inference (the phrases already generated, from the song loop), so the two cannot drift.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cc_motiongen.errors import ShapeError

POSITION_SCALE = 16  # phrase indices past this count as this one
STYLES = ("every_beat", "every_other", "double_time")  # data.synth_motion.ACCENT_STYLES
SECTIONS = ("intro", "verse", "chorus", "break", "bridge", "outro")  # data.synthetic + common


@dataclass(frozen=True)
class PhraseHistory:
    """The context inputs of one phrase (see the module docstring); NumPy, one sample."""

    summaries: np.ndarray  # (H, 2C) float32, most recent first, zero rows past count
    count: int
    position: np.ndarray  # (2,) float32
    bar_phase: float
    has_bars: bool
    style_id: int = -1
    section_id: int = -1


def phrase_summary(motion: np.ndarray) -> np.ndarray:
    """Normalised motion ``(F, C)`` -> ``(2C,)`` float32: mean and population std over time
    (what ``ContextTransformer.phrase_embedding`` computes in torch)."""
    if motion.ndim != 2 or motion.shape[0] < 1:
        raise ShapeError("a phrase summary needs motion (F, C)", found=motion.shape)
    x = motion.astype(np.float64)
    return np.concatenate([x.mean(axis=0), x.std(axis=0)]).astype(np.float32)


def label_id(names: Sequence[str], label: str | None) -> int:
    """The id of ``label`` in ``names``; -1 when it is None or unknown."""
    return names.index(label) if label in names else -1


def bar_phase(bar_times: np.ndarray, tempo: float | None, beats_per_bar: int = 4) -> float | None:
    """Where in its bar a phrase starts, from bar times relative to the phrase start (seconds):
    ``(-first_bar / bar_period) mod 1``; None without bars or tempo."""
    bars = np.asarray(bar_times, dtype=np.float64)
    if bars.size == 0 or not tempo or tempo <= 0:
        return None
    period = beats_per_bar * 60.0 / float(tempo)
    return float((-bars[0] / period) % 1.0)


def build_history(
    previous: Sequence[np.ndarray],
    limit: int,
    width: int,
    *,
    index: int,
    start_fraction: float,
    phase: float | None,
    style_id: int = -1,
    section_id: int = -1,
) -> PhraseHistory:
    """The :class:`PhraseHistory` of a phrase from the summaries of the phrases before it
    (``previous`` oldest first, each ``(width,)``, ``width = 2C``); the most recent ``limit``
    are kept."""
    if limit <= 0:
        raise ShapeError("the history needs room for a phrase", expected="> 0", found=limit)
    recent = list(previous)[-limit:][::-1]  # most recent first
    summaries = np.zeros((limit, width), dtype=np.float32)
    for slot, summary in enumerate(recent):
        summaries[slot] = summary
    position = np.array(
        [min(index, POSITION_SCALE) / POSITION_SCALE, float(np.clip(start_fraction, 0.0, 1.0))],
        dtype=np.float32,
    )
    return PhraseHistory(
        summaries=summaries,
        count=len(recent),
        position=position,
        bar_phase=0.0 if phase is None else float(phase),
        has_bars=phase is not None,
        style_id=style_id,
        section_id=section_id,
    )


def jitter_summaries(
    history: PhraseHistory, rng: np.random.Generator, share: float, std: float
) -> np.ndarray:
    """Summaries with each real phrase's row, with probability ``share``, shifted by Gaussian
    noise of ``std`` (the training stand-in for generated history; docs/context.md). The rng is
    drawn from in a fixed amount whatever the history holds, so later draws do not move."""
    rows = history.summaries.copy()
    hit = rng.random(rows.shape[0]) < share
    noise = rng.standard_normal(rows.shape).astype(np.float32) * np.float32(std)
    real = np.arange(rows.shape[0]) < history.count
    rows[hit & real] += noise[hit & real]
    half = rows.shape[1] // 2
    rows[:, half:] = np.abs(rows[:, half:])  # the std half stays non-negative
    return rows
