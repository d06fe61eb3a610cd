"""Track-aware splits (the training sets built on them: tests/training/test_train_data.py)."""

from __future__ import annotations

import random

import pytest

from cc_motiongen.data.loader import PhraseRef
from cc_motiongen.data.splits import split_tracks


def refs_of(tracks: int, sizes: list[int] | None = None) -> list[PhraseRef]:
    sizes = sizes or [1 + (t * 7) % 5 for t in range(tracks)]
    return [PhraseRef(f"t{t:03d}", f"p{k}") for t in range(tracks) for k in range(sizes[t])]


@pytest.mark.parametrize("seed", range(8))
def test_track_split_never_puts_a_track_on_both_sides(seed: int) -> None:
    refs = refs_of(30)
    train, val = split_tracks(refs, 0.2, seed, "track")
    assert sorted(train + val) == list(range(len(refs)))
    assert {refs[i].track_id for i in train}.isdisjoint({refs[i].track_id for i in val})
    assert len(val) >= 0.2 * len(refs)
    assert len(val) < 0.2 * len(refs) + 5  # at most one track (<= 5 phrases) past the target


def test_track_split_is_reproducible_and_independent_of_listing_order() -> None:
    refs = refs_of(20)
    train, val = split_tracks(refs, 0.25, 3)
    assert (train, val) == split_tracks(refs, 0.25, 3)
    shuffled = refs[:]
    random.Random(0).shuffle(shuffled)
    _, val2 = split_tracks(shuffled, 0.25, 3)
    assert {refs[i].track_id for i in val} == {shuffled[i].track_id for i in val2}
    assert val != split_tracks(refs, 0.25, 4)[1]


def test_track_split_keeps_a_track_for_training() -> None:
    refs = refs_of(2, [1, 1])
    train, val = split_tracks(refs, 0.9, 0)
    assert len(train) == 1 and len(val) == 1
    assert split_tracks(refs_of(1, [5]), 0.5, 0) == ([0, 1, 2, 3, 4], [])


def test_random_split_mixes_tracks_reproducibly() -> None:
    refs = refs_of(3, [10, 10, 10])
    train, val = split_tracks(refs, 0.2, 0, "random")
    assert len(val) == 6 and (train, val) == split_tracks(refs, 0.2, 0, "random")
    assert val != split_tracks(refs, 0.2, 1, "random")[1]
    assert len({refs[i].track_id for i in val}) > 1
