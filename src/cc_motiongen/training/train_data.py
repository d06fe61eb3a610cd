"""The seeded training and validation sets of a corpus (docs/training.md).

:func:`prepare_train_data` splits a corpus by track (:func:`cc_motiongen.data.splits.split_tracks`),
computes the normaliser on the training split (or takes a checkpoint's), and wraps both splits in
:class:`SeededDiffusionSamples`: an item is addressed by ``(index, sample_seed)``, the key of
:mod:`cc_motiongen.training.data_order`, and carries its augmentation and its diffusion draws
(step ``t``, ``noise``, conditioning-dropout ``drop``), all pure functions of that key. The
motion and audio widths are read from the data: :meth:`TrainData.unet_config` gives
the model its input widths without touching the user's settings.

The data cache (``data.cache``, ``data/cache.py``): ``auto`` is resolved once for the corpus
(:func:`resolved_cache`): prepared phrases stay in memory when they fit
``data.cache_memory_mb``, else on disk. A memory cache is filled before the first step (by the
normaliser's pass over the training split, or by :func:`warm` on resume); otherwise, without
DataLoader workers, the next ``data.prefetch`` batches are read and decoded in a thread while the
model trains (:class:`PrefetchingLoader`). Neither changes a batch: items are pure functions of
their keys.

A context model (``unet.history_context``) gets each phrase with its track's history
(``data/history.py``); its context draws (context dropout, the jitter of history summaries that
stands in for generated history, style/section dropout; docs/context.md) come from a NumPy
generator of the same sample seed, after the diffusion draws, so those are unchanged.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from queue import Empty, Full, Queue
from typing import Any, TypeVar

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from cc_motiongen.config import DataConfig, Settings, TrainingConfig, UNetConfig
from cc_motiongen.data.cache import cache_mode, prepared_bytes
from cc_motiongen.data.dataset import PhraseDataset, collate_phrases
from cc_motiongen.data.history import PhraseHistory, jitter_summaries
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.data.splits import split_tracks
from cc_motiongen.errors import DataError
from cc_motiongen.model.conditioning import ContextInputs
from cc_motiongen.training.data_order import SEED_MASK, SampleKey

log = logging.getLogger(__name__)

DRAW_KEYS = ("t", "noise", "drop", "context_drop")
CONTEXT_STREAM = 1  # the context draws' generator: SeedSequence([draw seed, this])


def split_seed(seed: int) -> tuple[int, int]:
    """(augmentation seed, diffusion-draw seed) derived from a sample seed."""
    aug, draws = np.random.SeedSequence(seed).generate_state(2, np.uint64)
    return int(aug), int(draws)


class SeededDiffusionSamples(Dataset):
    """A phrase dataset whose items also carry their own diffusion step, noise and dropout.

    ``key`` is ``(index, sample_seed)``. Augmentation (when ``augment``) gets its own seed; the
    diffusion step ``t``, the ``noise`` (same shape as the motion) and the conditioning-dropout
    decision ``drop`` come from one ``torch.Generator`` seeded from the sample seed.
    """

    def __init__(
        self,
        base: Dataset,
        *,
        timesteps: int,
        cond_dropout: float,
        augment: bool,
        context: TrainingConfig | None = None,
    ) -> None:
        self.base = base
        self.timesteps = timesteps
        self.cond_dropout = cond_dropout
        self.augment = augment
        self.context = context  # the context draws' rates; None: the history as it is

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    @property
    def decodes(self) -> bool:
        """Whether an item reads and decodes files (no memory cache holds its phrase)."""
        return getattr(self.base, "cache", "none") != "memory"

    def __getitem__(self, key: SampleKey) -> dict[str, Any]:
        index, seed = key
        aug_seed, draw_seed = split_seed(seed)
        item = dict(self.base[(index, aug_seed)] if self.augment else self.base[index])
        gen = torch.Generator().manual_seed(draw_seed)
        item["t"] = torch.randint(0, self.timesteps, (), generator=gen)
        item["noise"] = torch.randn(item["motion"].shape, generator=gen)
        item["drop"] = bool(torch.rand((), generator=gen).item() < self.cond_dropout)
        if "history" in item:
            item["context_drop"] = False
            if self.context is not None:
                context_draws(
                    item, np.random.default_rng([draw_seed, CONTEXT_STREAM]), self.context
                )
        return item


def context_draws(item: dict[str, Any], rng: np.random.Generator, cfg: TrainingConfig) -> None:
    """In place: context dropout, jittered history summaries, style and section dropout (a fixed
    number of draws whatever the item holds)."""
    history = PhraseHistory(
        item["history"].numpy(), int(item["history_count"]), item["position"].numpy(), 0.0, False
    )
    rows = jitter_summaries(history, rng, cfg.context_corrupt, cfg.context_corrupt_std)
    item["history"] = torch.from_numpy(rows)
    labels = rng.random(2) < cfg.context_label_dropout
    item["style_id"] = -1 if labels[0] else item["style_id"]
    item["section_id"] = -1 if labels[1] else item["section_id"]
    item["context_drop"] = bool(rng.random() < cfg.context_dropout)


def collate_draws(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``collate_phrases`` plus stacked ``t`` (B,) long, ``noise`` (B, 25, F), ``drop`` (B,)."""
    rest = [{k: v for k, v in item.items() if k not in DRAW_KEYS} for item in items]
    batch = dict(collate_phrases(rest))
    batch["t"] = torch.stack([item["t"] for item in items]).long()
    batch["noise"] = torch.stack([item["noise"] for item in items])
    batch["drop"] = torch.tensor([item["drop"] for item in items], dtype=torch.bool)
    if "context_drop" in items[0]:
        batch["context_drop"] = torch.tensor([i["context_drop"] for i in items], dtype=torch.bool)
    return batch


def batch_context(batch: dict[str, Any], device: torch.device) -> ContextInputs | None:
    """The batch's phrase histories as :class:`ContextInputs` on ``device``, context dropout
    applied (None for a model without history context)."""
    if "history" not in batch:
        return None
    inputs = ContextInputs(
        history=batch["history"],
        count=batch["history_count"],
        position=batch["position"],
        bar_phase=batch["bar_phase"],
        has_bars=batch["has_bars"],
        style_ids=batch["style_id"],
        section_ids=batch["section_id"],
    ).to(device)
    drop = batch.get("context_drop")
    return inputs if drop is None else inputs.dropped(drop.to(device))


class WithContext:
    """``net`` called with the batch's :class:`ContextInputs` as its context (so the
    ContextTransformer runs inside the (DDP) forward): the ``(x_t, t, audio, context)`` call
    the diffusion loss makes."""

    def __init__(self, net: torch.nn.Module, inputs: ContextInputs) -> None:
        self.net, self.inputs = net, inputs

    def __call__(self, x: Tensor, t: Tensor, audio: Tensor | None, context: Any = None) -> Tensor:
        return self.net(x, t, audio, self.inputs)


def with_context(net: torch.nn.Module, batch: dict[str, Any], device: torch.device) -> Any:
    """``net`` itself, or for a context model :class:`WithContext` of the batch's histories."""
    inputs = batch_context(batch, device)
    return net if inputs is None else WithContext(net, inputs)


def batch_loader(
    dataset: Dataset,
    order: Iterable[SampleKey],
    batch_size: int,
    *,
    seed: int,
    workers: int,
    pin: bool,
    prefetch: int = 0,
) -> DataLoader:
    """Batches of ``dataset`` (``collate_draws``) in the order of the keys of ``order``.

    A private generator keeps DataLoader start-up off the global torch RNG, which a resumed run
    restores exactly (an extra draw at a resume point would shift it). Items are pure functions
    of their keys, so any number of workers yields the same batches. Without workers, when
    items decode files (``dataset.decodes``: no memory cache), ``prefetch`` batches are made
    ahead in a thread (:class:`PrefetchingLoader`), the same batches in the same order; items
    from a memory cache cost less than the thread would save.
    """
    decodes = getattr(dataset, "decodes", True)
    return PrefetchingLoader(
        dataset,
        batch_size=batch_size,
        sampler=order,
        collate_fn=collate_draws,
        num_workers=workers,
        generator=torch.Generator().manual_seed(seed & SEED_MASK),
        pin_memory=pin,
        depth=prefetch if workers == 0 and decodes else 0,
    )


class PrefetchingLoader(DataLoader):
    """A DataLoader whose batches are made up to ``depth`` ahead in a background thread (0: as
    a plain DataLoader). The iterator is created in the caller's thread and consumed in order by
    one thread, so the batches and their order are the plain loader's; the thread stops when
    the caller's iteration ends or is dropped, and an error in it is raised in the caller."""

    def __init__(self, *args: Any, depth: int = 0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.depth = depth

    def __iter__(self) -> Any:
        batches = super().__iter__()
        return batches if self.depth == 0 else prefetched(batches, self.depth)


_T = TypeVar("_T")
_POLL_S = 0.1  # how often a blocked producer looks whether the consumer has gone


def prefetched(items: Iterator[_T], depth: int) -> Iterator[_T]:
    """``items`` in order, produced up to ``depth`` ahead by a daemon thread."""
    queue: Queue[tuple[str, Any]] = Queue(maxsize=depth)
    stop = threading.Event()

    def put(entry: tuple[str, Any]) -> bool:
        while not stop.is_set():
            try:
                queue.put(entry, timeout=_POLL_S)
                return True
            except Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put(("item", item)):
                    return
            put(("end", None))
        except BaseException as exc:  # handed to the consumer, raised there
            put(("error", exc))

    thread = threading.Thread(target=produce, name="ccmg-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            kind, value = _get(queue, thread)
            if kind == "end":
                return
            if kind == "error":
                raise value
            yield value
    finally:
        stop.set()
        thread.join(timeout=10 * _POLL_S)


def _get(queue: Queue[tuple[str, Any]], thread: threading.Thread) -> tuple[str, Any]:
    """The next entry; an error if the producer died without a word (it never should)."""
    while True:
        try:
            return queue.get(timeout=_POLL_S)
        except Empty:
            if not thread.is_alive() and queue.empty():
                message = "the prefetch thread ended without a batch or an error"
                raise RuntimeError(message) from None


@dataclass(frozen=True)
class TrainData:
    """The seeded training and validation sets of a corpus, its normaliser and data widths."""

    train: SeededDiffusionSamples
    val: SeededDiffusionSamples | None
    normalizer: Normalizer
    motion_channels: int  # read from the data, never from static defaults
    audio_channels: int

    @property
    def samples_per_epoch(self) -> int:
        return len(self.train)

    def unet_config(self, unet: UNetConfig) -> UNetConfig:
        """``unet`` with this data's motion and audio widths: the config the model is built
        from and stored with (the settings themselves keep what the user gave)."""
        widths = {"motion_channels": self.motion_channels, "audio_channels": self.audio_channels}
        return UNetConfig.model_validate({**unet.model_dump(), **widths})

    def with_normalizer(self, normalizer: Normalizer) -> TrainData:
        """The same sets normalised by ``normalizer`` (on every rank: the one rank 0 computed)."""
        return replace(
            self,
            train=_renormalized(self.train, normalizer),
            val=None if self.val is None else _renormalized(self.val, normalizer),
            normalizer=normalizer,
        )


def _renormalized(
    samples: SeededDiffusionSamples, normalizer: Normalizer
) -> SeededDiffusionSamples:
    return SeededDiffusionSamples(
        samples.base.with_normalizer(normalizer),  # type: ignore[attr-defined]
        timesteps=samples.timesteps,
        cond_dropout=samples.cond_dropout,
        augment=samples.augment,
        context=samples.context,
    )


def prepare_train_data(
    root: str, settings: Settings, normalizer: Normalizer | None = None
) -> TrainData:
    """Split the corpus by track, compute (or reuse) the normaliser, read the widths."""
    data = settings.data
    loader = PhraseLoader(root, settings.audio, data, settings.motion)
    trainable = [i for i in range(len(loader)) if loader.has_motion(i)]
    refs = loader.refs
    train_pos, val_pos = split_tracks(
        [refs[i] for i in trainable], data.val_fraction, data.split_seed, data.split
    )
    if not train_pos:
        raise DataError(
            "no phrase with motion to train on",
            file=root,
            expected=">= 1 phrase with a .motion.npy",
            found=len(trainable),
        )
    train_idx = [trainable[p] for p in train_pos]
    history = settings.unet.context_history if settings.unet.history_context else 0
    data = resolved_cache(data, len(trainable), settings)  # "auto": one choice for both splits
    base = PhraseDataset(loader, data, None, train=True, indices=train_idx, history=history)
    if normalizer is None:
        normalizer = Normalizer.compute(base)  # the training split only (fills a memory cache)
    elif data.cache == "memory":
        warm(base)  # a resumed run: decode before the first step, not during the first epoch
    timesteps, dropout = settings.diffusion.timesteps, settings.training.cond_dropout
    train = SeededDiffusionSamples(
        base.with_normalizer(normalizer),
        timesteps=timesteps,
        cond_dropout=dropout,
        augment=True,
        context=settings.training if history else None,
    )
    val = None
    if val_pos:
        val_idx = [trainable[p] for p in val_pos]
        held_out = PhraseDataset(
            loader, data, normalizer, train=False, indices=val_idx, history=history
        )
        val = SeededDiffusionSamples(held_out, timesteps=timesteps, cond_dropout=0.0, augment=False)
    first = train.base[0]  # the first sample's widths are those of every batch
    return TrainData(
        train, val, normalizer, int(first["motion"].shape[0]), int(first["audio"].shape[0])
    )


def resolved_cache(data: DataConfig, phrases: int, settings: Settings) -> DataConfig:
    """``data`` with ``cache: auto`` resolved for the corpus's ``phrases`` (logged)."""
    if data.cache != "auto":
        return data
    channels = settings.motion.channels + settings.audio.feature_dim
    mode = cache_mode(data, phrases, channels)
    need = prepared_bytes(phrases, data.target_frames, channels) / 2**20
    log.info(
        "data.cache auto: %s (%d phrases, about %.0f MB prepared; data.cache_memory_mb = %g)",
        mode,
        phrases,
        need,
        data.cache_memory_mb,
    )
    return data.model_copy(update={"cache": mode})


def warm(dataset: PhraseDataset) -> None:
    """Prepare every phrase of ``dataset`` once (into its cache), failures counted as usual."""
    for position in range(len(dataset)):
        dataset.sample_arrays(position)
