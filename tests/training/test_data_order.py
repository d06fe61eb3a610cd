"""The seeded, resumable data order: epochs, resume positions, rank shares and sample seeds."""

from __future__ import annotations

import pytest

from cc_motiongen.training.data_order import (
    STREAM_TRAIN,
    STREAM_VALIDATION,
    ResumableOrder,
    sample_seed,
)


def _order(num: int, seed: int, epoch: int) -> list[int]:
    stream = ResumableOrder(num, seed=seed, start=epoch * num, stop=(epoch + 1) * num)
    return [i for i, _ in stream]


def test_epoch_order_is_a_function_of_seed_and_epoch() -> None:
    first = _order(10, 3, 2)
    assert first == _order(10, 3, 2) and sorted(first) == list(range(10))
    assert first != _order(10, 3, 3) and first != _order(10, 4, 2)


def test_resuming_skips_exactly_the_consumed_keys_across_epochs() -> None:
    full = list(ResumableOrder(11, seed=0, stop=40))
    assert [i for i, _ in full[11:22]] == _order(11, 0, 1)  # epochs follow one another
    for start in (0, 1, 6, 11, 17, 40):
        stream = ResumableOrder(11, seed=0, start=start, stop=40)
        assert len(stream) == 40 - start
        assert list(stream) == full[start:]


def test_ranks_take_equal_shares_of_one_permutation() -> None:
    shares = [list(ResumableOrder(10, seed=1, stop=4, rank=r, world_size=3)) for r in range(3)]
    assert {len(s) for s in shares} == {4}
    covered = {i for share in shares for i, _ in share}
    assert covered == set(range(10))
    interleaved = [shares[k % 3][k // 3][0] for k in range(10)]
    assert interleaved == _order(10, 1, 0)  # rank r takes positions r, r + 3, ... of one order


def test_sample_seeds_differ_by_stream_epoch_and_index() -> None:
    seeds = {
        sample_seed(7, stream, epoch, index)
        for stream in (STREAM_TRAIN, STREAM_VALIDATION)
        for epoch in range(3)
        for index in range(5)
    }
    assert len(seeds) == 30


def _batches(stream: ResumableOrder, size: int) -> list[list[tuple[int, int]]]:
    keys = list(stream)
    return [keys[i : i + size] for i in range(0, len(keys), size)]


@pytest.mark.parametrize("world", [2, 3])
def test_ranks_split_every_global_batch_of_the_single_process_stream(world: int) -> None:
    n, batch, stop = 9, 6, 42  # 9 phrases: batches straddle epoch ends, 9 is not a multiple of 2
    single = _batches(ResumableOrder(n, seed=5, stop=stop), batch)
    local = batch // world
    ranks = [
        _batches(ResumableOrder(n, seed=5, stop=stop // world, rank=r, world_size=world), local)
        for r in range(world)
    ]
    assert len(single) == 7 and all(len(r) == 7 for r in ranks)
    for k, global_batch in enumerate(single):
        shares = [key for r in range(world) for key in ranks[r][k]]
        assert sorted(shares) == sorted(global_batch)  # the same samples and the same seeds
        assert all(len(ranks[r][k]) == local for r in range(world))
    # resuming at a global position starts each rank at position / world
    resumed = ResumableOrder(n, seed=5, start=12 // world, stop=stop // world, world_size=world)
    assert list(resumed) == [key for b in ranks[0][12 // batch :] for key in b]
