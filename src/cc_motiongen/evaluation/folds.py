"""Cross-validation folds of a corpus: track-disjoint, or style-disjoint.

:func:`cv_folds` groups tracks (one group per track, or one per metadata ``style`` with
``by="style"``), shuffles the sorted groups with the seed and deals them, largest first, to the
fold holding the fewest tracks so far. Every track is in exactly one test fold; a fold trains on
all the others. The result depends only on the set of track ids, their styles, ``k`` and the
seed, never on listing order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from cc_motiongen.errors import ConfigError

FoldBy = Literal["track", "style"]
FOLD_BY: tuple[FoldBy, ...] = ("track", "style")


@dataclass(frozen=True)
class Fold:
    """One fold: the tracks a model trains on and the tracks it is evaluated on."""

    index: int
    train_tracks: tuple[str, ...]
    test_tracks: tuple[str, ...]
    test_styles: tuple[str, ...] = ()  # the held-out tracks' styles (sorted; () when unknown)


def cv_folds(
    track_ids: Sequence[str],
    k: int,
    seed: int,
    by: FoldBy = "track",
    styles: Mapping[str, str | None] | None = None,
) -> list[Fold]:
    """``k`` folds over ``track_ids``: whole tracks (``by="track"``) or whole styles
    (``by="style"``, from ``styles``: track id -> metadata style) in each test fold.

    Raises ConfigError for ``k < 2``, ``k`` above the number of groups, an unknown ``by``,
    duplicate ids, or (``by="style"``) a track without a style.
    """
    tracks = sorted(track_ids)
    if len(set(tracks)) != len(tracks):
        dupes = sorted({t for t in tracks if tracks.count(t) > 1})
        raise ConfigError("duplicate track ids", key="track_ids", found=", ".join(dupes))
    groups = _groups(tracks, by, styles or {})
    if k < 2 or k > len(groups):
        unit = "tracks" if by == "track" else "styles"
        raise ConfigError(
            f"cross-validation needs 2 <= k <= the number of {unit} with motion",
            key="--cv",
            expected=f"2..{len(groups)}",
            found=k,
        )
    order = [sorted(groups)[i] for i in np.random.default_rng(seed).permutation(len(groups))]
    order.sort(key=lambda name: -len(groups[name]))  # stable: the seeded order breaks ties
    members: list[list[str]] = [[] for _ in range(k)]
    for name in order:
        target = min(range(k), key=lambda i: (len(members[i]), i))
        members[target].extend(groups[name])
    return [_fold(i, tracks, test, styles or {}) for i, test in enumerate(members)]


def _groups(tracks: list[str], by: str, styles: Mapping[str, str | None]) -> dict[str, list[str]]:
    """Group name -> its tracks: one per track, or one per style."""
    if by == "track":
        return {track: [track] for track in tracks}
    if by != "style":
        raise ConfigError(
            "unknown fold grouping", key="--cv-by", expected="track | style", found=by
        )
    missing = [track for track in tracks if not styles.get(track)]
    if missing:
        raise ConfigError(
            "--cv-by style needs a style in every track's metadata.json",
            key="$.style",
            expected="a style string",
            found=f"none in {len(missing)} track(s): {', '.join(missing[:5])}",
        )
    groups: dict[str, list[str]] = {}
    for track in tracks:
        groups.setdefault(str(styles[track]), []).append(track)
    return groups


def _fold(index: int, tracks: list[str], test: list[str], styles: Mapping[str, Any]) -> Fold:
    held_out = set(test)
    return Fold(
        index=index,
        train_tracks=tuple(t for t in tracks if t not in held_out),
        test_tracks=tuple(sorted(held_out)),
        test_styles=tuple(sorted({str(styles[t]) for t in held_out if styles.get(t)})),
    )
