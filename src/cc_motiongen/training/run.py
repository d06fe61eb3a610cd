"""Setting up a training run: resume or fresh start, settings, data widths.

``train`` picks the checkpoint to continue from
(``--resume`` needs one, ``--resume auto`` takes one when present, a plain start refuses a run
folder that already has checkpoints), restores the stored settings and normaliser on resume,
checks the data's widths and runs the :class:`~cc_motiongen.training.trainer.Trainer`, which
builds the model with the data's widths (the settings keep what the user gave).
``smoke_settings`` gives the tiny ``--smoke`` defaults, beneath every explicit setting.

With a bucket (``cloud.gcs_bucket`` or ``--out gs://BUCKET/PREFIX``) the checkpoint is the
newest valid one of the local run folder and the bucket (:mod:`cc_motiongen.training.cloud`),
and every folder written is uploaded. Under torchrun rank 0 alone chooses, reads and writes;
it broadcasts the checkpoint's files and the normaliser, so every rank starts from the same
state without a shared file system (:mod:`cc_motiongen.distributed`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Literal

from cc_motiongen.checkpoint.exported import export_latest
from cc_motiongen.checkpoint.folder import CheckpointStorage
from cc_motiongen.checkpoint.training import (
    CHECKPOINTS_DIR,
    TrainingCheckpoint,
    checkpoint_from_files,
    latest_checkpoint,
    newest_intact,
    read_checkpoint_files,
    step_folder_name,
)
from cc_motiongen.config import Settings, settings_from_dict, settings_to_dict
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.distributed import DistContext
from cc_motiongen.errors import CheckpointError, DataError
from cc_motiongen.training.cloud import BucketMirror, RunLocation, run_location
from cc_motiongen.training.train_data import TrainData, prepare_train_data
from cc_motiongen.training.trainer import Trainer, TrainResult

log = logging.getLogger(__name__)

ResumeMode = Literal["never", "required", "auto"]
PREEMPTED_EXIT = 143  # 128 + SIGTERM, as a process killed by it
# On resume the model, data and optimisation settings come from the checkpoint; these sections
# (run length and cadences, where and how this invocation runs) come from the new invocation, so
# a cloud job may extend a run.
INVOCATION_SECTIONS = ("run", "cloud", "distributed")
DATA_WIDTH_KEYS = ("motion_channels", "audio_channels")
SMOKE_DEFAULTS: dict[str, dict[str, Any]] = {
    "unet": {
        "base_channels": 16,
        "channel_mults": [1, 2],
        "attention_levels": [1],
        "attention_heads": 2,
        "norm_groups": 8,
        "time_embed_dim": 32,
        "conditioner_channels": 16,
    },
    "diffusion": {"timesteps": 100},
    "data": {"target_frames": 32},
    "sampling": {"steps": 5},
    "training": {"batch_size": 4, "warmup_steps": 2},
    "run": {
        "max_steps": 20,
        "checkpoint_every": 10,
        "log_every": 1,
        "val_every": 10,
        "sample_every": 10,
    },
}


def smoke_settings(settings: Settings) -> Settings:
    """Tiny --smoke defaults, beneath every explicit setting (environment, file, flags).

    Built from the explicit settings and the smoke defaults alone, so every other field stays
    unset (``model_fields_set``): checks of what the user chose, such as ``cloud.gcs_prefix``
    against ``--out gs://BUCKET/PREFIX``, see the user's choices only.
    """
    doc = settings.model_dump(mode="json", exclude_unset=True)
    for section, values in SMOKE_DEFAULTS.items():
        explicit = doc.setdefault(section, {})
        explicit.update({k: v for k, v in values.items() if k not in explicit})
    return settings_from_dict(doc)


def resumed_settings(stored: Settings, current: Settings) -> Settings:
    """The checkpoint's settings with the run length and cadences of this invocation."""
    doc, now = settings_to_dict(stored), settings_to_dict(current)
    for section in INVOCATION_SECTIONS:
        doc[section] = now[section]
    doc["device"] = now["device"]
    ignored = [
        f"{section}.{key}"
        for section, values in now.items()
        if isinstance(values, dict)
        for key, value in values.items()
        if doc[section][key] != value and not (section == "unet" and key in DATA_WIDTH_KEYS)
    ]
    if ignored:
        log.warning("resuming with the checkpoint's settings; ignored: %s", ", ".join(ignored))
    return settings_from_dict(doc)


def check_data_widths(settings: Settings, data: TrainData, resumed: bool) -> None:
    """The data's motion width must be motion.channels; a resumed run's model (its stored unet
    config) must take the data's audio width. Raises DataError naming the key."""
    if data.motion_channels != settings.motion.channels:
        raise DataError(
            "the data's motion width differs from motion.channels",
            key="motion.channels",
            expected=settings.motion.channels,
            found=data.motion_channels,
        )
    stored = settings.unet.audio_channels
    if resumed and stored != data.audio_channels:
        raise DataError(
            "the data's audio width differs from the checkpoint's model",
            key="unet.audio_channels",
            expected=stored,
            found=data.audio_channels,
        )


def checkpoint_to_resume(
    run_dir: Path, mode: ResumeMode, remote: BucketMirror | None = None
) -> Path | None:
    """The checkpoint to continue from: --resume needs one, auto takes one if present.

    With a bucket, the newest valid checkpoint of the run folder and the bucket (downloaded
    into the run folder when the bucket's is at least as new; see ``BucketMirror.newest``).
    """
    latest, damaged = newest_intact(run_dir, log.warning)  # each damaged one named on stderr
    where = f"{run_dir / CHECKPOINTS_DIR}" + ("" if remote is None else f" or {remote.url}")
    if latest is None and damaged and (remote is None or not remote.complete_steps()):
        raise CheckpointError(
            "every checkpoint of the run folder is damaged; refusing to start over on top of "
            "them (move them away, or choose another --out)",
            file=where,
            found=", ".join(path.name for path in damaged),
        )
    if mode == "never":
        remote_steps = [] if remote is None else remote.complete_steps()
        if latest is not None or remote_steps:
            found = latest.name if latest is not None else step_folder_name(remote_steps[0])
            raise CheckpointError(
                "the run folder already holds checkpoints; pass --resume (or --resume auto) to "
                "continue it, or choose another --out (or cloud.gcs_prefix)",
                file=where,
                found=found,
            )
        return None
    if remote is not None:
        latest = remote.newest(latest)
    if mode == "required" and latest is None:
        raise CheckpointError(
            "--resume: there is no valid checkpoint to resume from (use --resume auto to start "
            "fresh when there is none)",
            file=where,
        )
    return latest


def mirror_for(location: RunLocation, settings: Settings) -> BucketMirror | None:
    """The bucket mirror of a run location, when it has a bucket."""
    if location.bucket is None:
        return None
    return BucketMirror(location, keep_last=settings.run.keep_last)


def _resume_files(
    location: RunLocation, mode: ResumeMode, mirror: BucketMirror | None, dist: DistContext
) -> tuple[dict[str, bytes] | None, Path | None]:
    """Rank 0 picks the checkpoint and reads it; every rank receives its files."""
    path, files = None, None
    if dist.is_main:
        path = checkpoint_to_resume(location.local, mode, mirror)
        files = read_checkpoint_files(path) if path is not None else None
    return dist.broadcast_files(files), path


def _agreed_data(data: TrainData, dist: DistContext) -> TrainData:
    """Every rank normalises with rank 0's statistics (bitwise, whatever the hardware)."""
    doc = dist.broadcast_json(data.normalizer.to_dict())
    if doc is None or doc == data.normalizer.to_dict():
        return data
    log.info("rank %d: using rank 0's normalisation statistics", dist.rank)
    return data.with_normalizer(Normalizer.from_dict(doc))


def train(
    data_root: str,
    run_dir: str | Path,
    settings: Settings,
    *,
    resume: ResumeMode = "never",
    storage: CheckpointStorage | None = None,
    dist: DistContext | None = None,
) -> TrainResult:
    """Train (or continue) a run: the ``cc-motiongen train`` command without its parsing.

    ``run_dir`` is a local folder or ``gs://BUCKET/PREFIX``; ``storage`` overrides the bucket
    mirror; ``dist`` is the torchrun context (default: the single process).
    """
    dist = dist or DistContext()
    location = run_location(run_dir, settings.cloud)
    mirror = mirror_for(location, settings) if dist.is_main else None
    files, path = _resume_files(location, resume, mirror, dist)
    ckpt: TrainingCheckpoint | None = None
    if files is not None:
        step_dir = path or location.local / CHECKPOINTS_DIR / "(rank 0's checkpoint)"
        ckpt = checkpoint_from_files(files, step_dir)
        path = location.local / CHECKPOINTS_DIR / step_folder_name(ckpt.progress.step)
        settings = resumed_settings(settings_from_dict(ckpt.settings), settings)
    normalizer = Normalizer.from_dict(ckpt.normalizer) if ckpt is not None else None
    data = prepare_train_data(data_root, settings, normalizer)
    if ckpt is None:
        data = _agreed_data(data, dist)
    check_data_widths(settings, data, resumed=ckpt is not None)
    if dist.is_main:
        location.local.mkdir(parents=True, exist_ok=True)
    trainer = Trainer(settings, data, location.local, storage=storage or mirror, dist=dist)
    if ckpt is not None and path is not None:
        trainer.restore(ckpt, path)
        log.info("resumed %s at optimizer step %d", path, ckpt.progress.step)
    return trainer.fit()


def export_run(run_dir: str | Path, settings: Settings) -> Path:
    """``--export-only``: write RUN/model from the newest checkpoint (local or in the bucket)."""
    location = run_location(run_dir, settings.cloud)
    mirror = mirror_for(location, settings)
    if mirror is not None:
        mirror.newest(latest_checkpoint(location.local))
    return export_latest(location.local, storage=mirror, warn=log.warning)
