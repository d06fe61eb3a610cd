"""Train/validation splits of a corpus (docs/data.md).

The paper's helper splits phrase indices at random and warns that phrases of one track then leak
into validation. Here the default is :func:`split_tracks` with ``mode="track"``: whole tracks go
to one side, chosen by a seeded shuffle of the sorted track ids (so the split depends only on the
set of tracks and the seed, not on listing order). ``mode="random"`` keeps the paper's phrase
split for smoke tests.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

logger = logging.getLogger(__name__)

SplitMode = Literal["track", "random"]


def split_tracks(
    refs: Sequence[Any], val_fraction: float, seed: int, mode: SplitMode = "track"
) -> tuple[list[int], list[int]]:
    """``(train_indices, val_indices)`` into ``refs`` (items with a ``track_id``), both sorted.

    ``track``: tracks are drawn into validation until it holds at least ``val_fraction`` of the
    phrases, always leaving one track for training; no track is on both sides. ``random``: a
    seeded permutation of the phrases (tracks may leak).
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), found {val_fraction}")
    if mode not in ("track", "random"):
        raise ValueError(f"split mode must be 'track' or 'random', found {mode!r}")
    n = len(refs)
    rng = np.random.default_rng(seed)
    if val_fraction == 0.0 or n < 2:
        return list(range(n)), []
    if mode == "random":
        n_val = min(n - 1, max(1, round(val_fraction * n)))
        val = set(rng.permutation(n)[:n_val].tolist())
    else:
        val = _track_split(refs, val_fraction, rng)
    train = [i for i in range(n) if i not in val]
    return train, sorted(val)


def _track_split(refs: Sequence[Any], val_fraction: float, rng: np.random.Generator) -> set[int]:
    by_track: dict[str, list[int]] = {}
    for i, ref in enumerate(refs):
        by_track.setdefault(ref.track_id, []).append(i)
    tracks = sorted(by_track)
    if len(tracks) < 2:
        logger.warning("only one track (%s): the validation split is empty", tracks[0])
        return set()
    order = [tracks[k] for k in rng.permutation(len(tracks))]
    wanted, val = val_fraction * len(refs), set[int]()
    for track in order[:-1]:  # the last track always stays in training
        if len(val) >= wanted:
            break
        val.update(by_track[track])
    return val
