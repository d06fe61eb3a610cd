"""Exported models: writing ``RUN/model`` and loading a denoiser for inference.

An exported model is a folder in the format of :mod:`cc_motiongen.checkpoint.folder` holding
``model.safetensors`` (the EMA weights), ``config.json``, ``normalizer.json`` and
``MANIFEST.json``: a training checkpoint without optimizer state. :func:`load_model` also reads
the EMA weights of a training checkpoint, or of a run folder's newest one. Inference imports
this module, never the trainer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from cc_motiongen.checkpoint.folder import (
    KIND_MODEL,
    MANIFEST_NAME,
    CheckpointStorage,
    LocalStorage,
    json_bytes,
    parse_json,
    read_manifest,
    read_verified,
    write_folder,
)
from cc_motiongen.checkpoint.tensors import check_unwrapped, parse_tensors, tensor_bytes
from cc_motiongen.checkpoint.training import (
    CHECKPOINTS_DIR,
    latest_checkpoint,
    load_checkpoint,
    newest_intact,
)
from cc_motiongen.config import Settings, settings_from_dict
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import CheckpointError
from cc_motiongen.model.denoiser import build_denoiser
from cc_motiongen.model.diffusion import GaussianDiffusion

MODEL_DIR = "model"
MODEL_WEIGHTS = "model.safetensors"
EMA_WEIGHTS = "ema.safetensors"  # the weights inference takes from a training checkpoint


@dataclass(frozen=True)
class LoadedModel:
    """A denoiser ready for sampling, with its diffusion, settings and normalisation."""

    denoiser: nn.Module  # forward (x_t, t, audio, context) -> output, in eval mode
    diffusion: GaussianDiffusion
    settings: Settings
    normalizer: Normalizer
    step: int = 0
    source: Path | None = None


def export_model(
    out_dir: str | Path,
    *,
    weights: dict[str, torch.Tensor],
    settings: dict[str, Any],
    normalizer: dict[str, Any],
    step: int,
    storage: CheckpointStorage | None = None,
) -> Path:
    """Write an inference model folder (EMA weights, config, normalisation, manifest)."""
    check_unwrapped(weights, "model")
    payload = {
        MODEL_WEIGHTS: tensor_bytes(weights),
        "config.json": json_bytes(settings),
        "normalizer.json": json_bytes(normalizer),
    }
    return write_folder(Path(out_dir), KIND_MODEL, step, payload, storage or LocalStorage())


def export_latest(
    run_dir: str | Path,
    *,
    storage: CheckpointStorage | None = None,
    warn: Callable[[str], None] = lambda line: None,
) -> Path:
    """Export ``RUN/model`` from the EMA weights of the run's newest intact checkpoint (each
    damaged newer one named through ``warn``); refused when ``RUN/model`` already holds newer
    weights than that checkpoint's (a model never goes back to older weights silently)."""
    latest, _ = newest_intact(run_dir, warn)
    if latest is None:
        raise CheckpointError("no valid checkpoint to export", file=Path(run_dir) / CHECKPOINTS_DIR)
    ckpt = load_checkpoint(latest)
    exported = exported_step(Path(run_dir) / MODEL_DIR)
    if exported is not None and exported > ckpt.progress.step:
        raise CheckpointError(
            "the exported model holds newer weights than the newest intact checkpoint; "
            "refusing to replace it with older ones",
            file=Path(run_dir) / MODEL_DIR,
            key="step",
            expected=f"a checkpoint at step >= {exported}",
            found=f"{latest.name} (step {ckpt.progress.step})",
        )
    return export_model(
        Path(run_dir) / MODEL_DIR,
        weights=ckpt.ema,
        settings=ckpt.settings,
        normalizer=ckpt.normalizer,
        step=ckpt.progress.step,
        storage=storage,
    )


def exported_step(folder: Path) -> int | None:
    """The step of the exported model in ``folder`` (None when there is none, or its manifest
    is damaged: then nothing valid is replaced)."""
    try:
        step = read_manifest(folder, KIND_MODEL).get("step")
    except CheckpointError:
        return None
    return step if isinstance(step, int) and not isinstance(step, bool) else None


def _resolve_model_source(path: Path) -> tuple[Path, str]:
    """(folder, weights file): an exported model, a checkpoint, or a run folder."""
    if (path / MANIFEST_NAME).is_file():
        kind = read_manifest(path).get("kind")
        return path, MODEL_WEIGHTS if kind == KIND_MODEL else EMA_WEIGHTS
    if (path / MODEL_DIR / MANIFEST_NAME).is_file():
        return path / MODEL_DIR, MODEL_WEIGHTS
    latest = latest_checkpoint(path)
    if latest is None:
        raise CheckpointError(
            "no model found: expected an exported model folder (with MANIFEST.json), a run "
            "folder with model/ or a valid checkpoints/step-* folder",
            file=path,
        )
    return latest, EMA_WEIGHTS


def _denoiser(settings: Settings, weights: dict[str, torch.Tensor], file: Path) -> nn.Module:
    """The denoiser of the stored unet config with ``weights`` loaded strictly."""
    denoiser = build_denoiser(settings.unet)
    try:
        denoiser.load_state_dict(weights, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(
            f"weights do not fit the stored unet config: {exc}", file=file
        ) from exc
    return denoiser


def load_model(path: str | Path, *, device: str = "cpu") -> LoadedModel:
    """Load a denoiser for inference from ``RUN/model``, a checkpoint, or a run folder.

    A run folder uses ``RUN/model`` when present, else the EMA weights of its latest valid
    checkpoint. Weights are verified against the manifest and read with safetensors only.
    """
    folder, weights_name = _resolve_model_source(Path(path))
    manifest = read_manifest(folder)

    def doc(name: str) -> dict[str, Any]:
        return parse_json(read_verified(folder, manifest, name), folder / name)

    settings = settings_from_dict(doc("config.json"))
    norm_doc = doc("normalizer.json")
    weights_file = folder / weights_name
    weights = parse_tensors(read_verified(folder, manifest, weights_name), weights_file)
    denoiser = _denoiser(settings, weights, weights_file)
    return LoadedModel(
        denoiser=denoiser.to(device).eval(),
        diffusion=GaussianDiffusion(settings.diffusion).to(device),
        settings=settings,
        normalizer=Normalizer.from_dict(norm_doc),
        step=int(manifest.get("step", 0)),
        source=folder,
    )
