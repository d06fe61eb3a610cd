"""The seeded, resumable order of training samples and their seeds.

Exact resume holds by construction:

* the order of an epoch is a permutation drawn from ``(seed, epoch)`` alone;
* every random draw for a sample (augmentation, diffusion step, noise, conditioning dropout)
  comes from generators seeded by ``(seed, epoch, sample index)``, so data-loader workers, a
  resumed run and several ranks all see the same numbers;
* :class:`ResumableOrder` is one stream of keys over consecutive epochs (the *global* stream:
  sample ``n`` is position ``n % N`` of epoch ``n // N``); it starts at the number of samples
  already consumed and skips them without loading anything. With ``world_size > 1`` (torchrun,
  :mod:`cc_motiongen.distributed`) rank ``r`` takes the global samples
  ``r, r + W, r + 2W, ...``: a global batch of ``B`` consecutive samples is split into ``W``
  equal shares of ``B / W``, so ``W`` ranks and one process see the same samples with the same
  draws, and a run may resume on another number of ranks. No sample is repeated to pad shares
  (the stream runs on across epoch ends, so shares are always equal).

What a key's seed draws is :mod:`cc_motiongen.training.train_data`'s business. (The name
"sampler" belongs to the diffusion sampler of :mod:`cc_motiongen.inference.sampler`; this is
the *data order*, a ``torch.utils.data.Sampler`` only by type.)
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from torch.utils.data import Sampler

SEED_MASK = 2**64 - 1
STREAM_ORDER = 0
STREAM_TRAIN = 1
STREAM_VALIDATION = 2
STREAM_SAMPLING = 3

SampleKey = tuple[int, int]  # (dataset index, sample seed)


def sample_seed(seed: int, stream: int, epoch: int, index: int) -> int:
    """A 64-bit seed for one sample of one epoch of one stream (train, validation, ...)."""
    entropy = [seed & SEED_MASK, stream, epoch, index]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0])


def epoch_permutation(num_samples: int, seed: int, epoch: int) -> np.ndarray:
    """The order of ``epoch``: a permutation of ``range(num_samples)`` from (seed, epoch)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed & SEED_MASK, STREAM_ORDER, epoch]))
    return rng.permutation(num_samples)


class ResumableOrder(Sampler[SampleKey]):
    """This rank's stream of ``(index, sample_seed)`` keys over consecutive epochs.

    Global sample ``n`` is position ``n % num_samples`` of epoch ``n // num_samples``; this rank
    yields the global samples ``n = m * world_size + rank`` for its local positions
    ``m = start .. stop-1``. So batches run on across epoch boundaries, a run resumes by
    starting the stream at the number of samples it had consumed (divided by the world size),
    and ``W`` ranks taking local batches of ``B / W`` together see the global batches of ``B``.
    """

    def __init__(
        self,
        num_samples: int,
        *,
        seed: int,
        stop: int,
        start: int = 0,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        if num_samples <= 0:
            raise ValueError(f"a data order needs at least one sample, found {num_samples}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} is outside 0..{world_size - 1}")
        if not 0 <= start <= stop:
            raise ValueError(f"the stream needs 0 <= start <= stop, found {start}, {stop}")
        self.num_samples, self.seed = num_samples, seed
        self.rank, self.world_size = rank, world_size
        self.start, self.stop = start, stop

    def global_sample(self, local: int) -> int:
        """The global stream position of this rank's local position ``local``."""
        return local * self.world_size + self.rank

    def __iter__(self) -> Iterator[SampleKey]:
        epoch, order = -1, np.empty(0, dtype=np.int64)
        for m in range(self.start, self.stop):
            n = self.global_sample(m)
            if n // self.num_samples != epoch:
                epoch = n // self.num_samples
                order = epoch_permutation(self.num_samples, self.seed, epoch)
            index = int(order[n % self.num_samples])
            yield index, sample_seed(self.seed, STREAM_TRAIN, epoch, index)

    def __len__(self) -> int:
        return self.stop - self.start


def validation_keys(num_samples: int, seed: int) -> list[SampleKey]:
    """Fixed keys for the held-out set: the same draws at every validation."""
    return [(i, sample_seed(seed, STREAM_VALIDATION, 0, i)) for i in range(num_samples)]
