"""Training checkpoints: what a run needs to continue bit-identically.

A training checkpoint is a folder ``RUN/checkpoints/step-XXXXXXXX/`` in the format of
:mod:`cc_motiongen.checkpoint.folder`::

    model.safetensors      the unwrapped denoiser (no ``module.`` / ``_orig_mod.`` prefixes)
    ema.safetensors        EMA weights (what inference uses)
    optimizer.safetensors  optimizer state tensors, keys ``state.<param>.<name>``
    rng.safetensors        torch CPU and CUDA generator states (uint8)
    state.json             schema version, progress, scheduler, scaler, the non-tensor optimizer
                           state and the Python / NumPy RNG states
    config.json            ``settings_to_dict(settings)``
    normalizer.json        the normalisation statistics of the training split
    MANIFEST.json          size and SHA-256 of every file above, written last

The step lives inside the folder (``state.json`` and the manifest); the folder name only orders
them. The newest ``keep_last`` valid folders are kept.
"""

from __future__ import annotations

import random
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from cc_motiongen.checkpoint.folder import (
    KIND_CHECKPOINT,
    MANIFEST_NAME,
    SCHEMA_VERSION,
    CheckpointStorage,
    LocalStorage,
    json_bytes,
    parse_json,
    parse_manifest,
    read_manifest,
    verified,
    verify_folder,
    write_folder,
)
from cc_motiongen.checkpoint.tensors import check_unwrapped, parse_tensors, tensor_bytes
from cc_motiongen.errors import CheckpointError

CHECKPOINTS_DIR = "checkpoints"
STEP_PREFIX = "step-"
STEP_DIGITS = 8
_STEP_NAME = re.compile(rf"^{STEP_PREFIX}(\d{{{STEP_DIGITS}}})$")

# ---------------------------------------------------------------- records


@dataclass(frozen=True)
class Progress:
    """Where training stands: the next batch is at ``position`` of ``epoch``'s (rank) share."""

    epoch: int
    step: int  # optimizer steps done
    position: int  # samples of this epoch already consumed
    samples_seen: int


@dataclass(frozen=True)
class RngState:
    """Global RNG states of Python, NumPy, torch and CUDA (JSON-safe except the tensors)."""

    python: list[Any]
    numpy: dict[str, Any]
    torch: Tensor  # uint8
    cuda: tuple[Tensor, ...] = ()

    @classmethod
    def capture(cls) -> RngState:
        version, internal, gauss = random.getstate()
        state = np.random.get_state(legacy=False)
        state = {**state, "state": {**state["state"], "key": state["state"]["key"].tolist()}}
        cuda = tuple(torch.cuda.get_rng_state_all()) if torch.cuda.is_available() else ()
        return cls([version, list(internal), gauss], state, torch.get_rng_state(), cuda)

    def restore(self) -> None:
        version, internal, gauss = self.python
        random.setstate((version, tuple(internal), gauss))
        key = np.asarray(self.numpy["state"]["key"], dtype=np.uint32)
        np.random.set_state({**self.numpy, "state": {**self.numpy["state"], "key": key}})
        torch.set_rng_state(self.torch)
        if self.cuda and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(list(self.cuda))


@dataclass(frozen=True)
class TrainingCheckpoint:
    """Everything needed to continue a run bit-identically."""

    progress: Progress
    settings: dict[str, Any]  # settings_to_dict(settings)
    normalizer: dict[str, Any]  # Normalizer.to_dict()
    model: dict[str, torch.Tensor]
    ema: dict[str, torch.Tensor]
    optimizer: dict[str, Any]  # torch optimizer state_dict layout
    scheduler: dict[str, Any]
    scaler: dict[str, Any]
    rng: RngState


# ---------------------------------------------------------------- optimizer flattening


def _split_optimizer(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(tensors keyed ``state.<param>.<name>``, the JSON rest) of an optimizer state dict."""
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, entry in state["state"].items():
        for name, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{pid}.{name}"] = value
            else:
                scalars.setdefault(str(pid), {})[name] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def _join_optimizer(tensors: dict[str, torch.Tensor], doc: dict[str, Any]) -> dict[str, Any]:
    """The optimizer state dict back from :func:`_split_optimizer`'s two halves."""
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        _, pid, name = key.split(".", 2)
        state.setdefault(int(pid), {})[name] = value
    for pid, entry in doc["scalars"].items():
        state.setdefault(int(pid), {}).update(entry)
    return {"state": state, "param_groups": doc["param_groups"]}


# ---------------------------------------------------------------- save and retain


def step_folder_name(step: int) -> str:
    return f"{STEP_PREFIX}{step:0{STEP_DIGITS}d}"


def _step_folders(run_dir: str | Path) -> list[tuple[int, Path, CheckpointError | None]]:
    """Every ``step-*`` folder of a run, oldest first, with why it is damaged (None: its
    manifest is present and consistent). Staging (.tmp-) and retired (.old-) folders are
    never resumed from."""
    root = Path(run_dir) / CHECKPOINTS_DIR
    if not root.is_dir():
        return []
    found: list[tuple[int, Path, CheckpointError | None]] = []
    for child in root.iterdir():
        match = _STEP_NAME.match(child.name)
        if not match or not child.is_dir():
            continue
        damage: CheckpointError | None = None
        try:
            read_manifest(child, KIND_CHECKPOINT)
        except CheckpointError as exc:
            damage = exc
        found.append((int(match.group(1)), child, damage))
    return sorted(found, key=lambda entry: entry[0])


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Valid checkpoint folders of a run (manifest present and consistent), oldest first."""
    return [path for _, path, damage in _step_folders(run_dir) if damage is None]


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest valid checkpoint of a run folder, or None."""
    valid = list_checkpoints(run_dir)
    return valid[-1] if valid else None


def newest_intact(
    run_dir: str | Path, warn: Callable[[str], None]
) -> tuple[Path | None, list[Path]]:
    """The newest checkpoint whose every file matches its manifest (size and SHA-256), and
    the damaged step folders newer than it, each named through ``warn`` as it is skipped
    (an older checkpoint is never taken silently)."""
    skipped: list[Path] = []
    for _, path, damage in reversed(_step_folders(run_dir)):
        if damage is None:
            try:
                verify_folder(path, KIND_CHECKPOINT)
                return path, skipped
            except CheckpointError as exc:
                damage = exc
        warn(f"skipping the damaged checkpoint {path}: {damage}")
        skipped.append(path)
    return None, skipped


def _payload(ckpt: TrainingCheckpoint) -> dict[str, bytes]:
    """The data files of a checkpoint folder (everything but the manifest)."""
    opt_tensors, opt_doc = _split_optimizer(ckpt.optimizer)
    rng_tensors = {"torch": ckpt.rng.torch} | {f"cuda.{i}": s for i, s in enumerate(ckpt.rng.cuda)}
    state = {
        "schema_version": SCHEMA_VERSION,
        "progress": vars(ckpt.progress),
        "scheduler": ckpt.scheduler,
        "scaler": ckpt.scaler,
        "optimizer": opt_doc,
        "rng": {"python": ckpt.rng.python, "numpy": ckpt.rng.numpy, "cuda": len(ckpt.rng.cuda)},
    }
    return {
        "model.safetensors": tensor_bytes(ckpt.model),
        "ema.safetensors": tensor_bytes(ckpt.ema),
        "optimizer.safetensors": tensor_bytes(opt_tensors),
        "rng.safetensors": tensor_bytes(rng_tensors),
        "state.json": json_bytes(state),
        "config.json": json_bytes(ckpt.settings),
        "normalizer.json": json_bytes(ckpt.normalizer),
    }


def save_checkpoint(
    run_dir: str | Path,
    ckpt: TrainingCheckpoint,
    *,
    keep_last: int,
    storage: CheckpointStorage | None = None,
) -> Path:
    """Write ``RUN/checkpoints/step-XXXXXXXX`` atomically and keep the newest ``keep_last``."""
    storage = storage or LocalStorage()
    check_unwrapped(ckpt.model, "model")
    check_unwrapped(ckpt.ema, "EMA")
    final = Path(run_dir) / CHECKPOINTS_DIR / step_folder_name(ckpt.progress.step)
    write_folder(final, KIND_CHECKPOINT, ckpt.progress.step, _payload(ckpt), storage)
    for old in list_checkpoints(run_dir)[:-keep_last]:
        storage.remove(old)
    return final


# ---------------------------------------------------------------- load


def read_checkpoint_files(path: str | Path) -> dict[str, bytes]:
    """The raw files of a checkpoint folder, manifest included (see checkpoint_from_files)."""
    folder = Path(path)
    manifest = read_manifest(folder, KIND_CHECKPOINT)
    names = [*manifest["files"], MANIFEST_NAME]
    return {name: (folder / name).read_bytes() for name in names}


def load_checkpoint(path: str | Path) -> TrainingCheckpoint:
    """Read a checkpoint folder, verifying every hash; never unpickles anything."""
    return checkpoint_from_files(read_checkpoint_files(path), path)


def _verified_reader(files: dict[str, bytes], folder: Path) -> Callable[[str], bytes]:
    """``raw(name)``: the bytes of one file of ``files``, checked against their manifest."""
    if MANIFEST_NAME not in files:
        raise CheckpointError("checkpoint has no MANIFEST.json (incomplete write?)", file=folder)
    manifest = parse_manifest(files[MANIFEST_NAME], folder / MANIFEST_NAME, KIND_CHECKPOINT)

    def raw(name: str) -> bytes:
        if name not in files:
            raise CheckpointError("file listed in the manifest is missing", file=folder / name)
        return verified(folder / name, files[name], manifest)

    return raw


def checkpoint_from_files(files: dict[str, bytes], path: str | Path) -> TrainingCheckpoint:
    """A checkpoint from its raw files (``name -> bytes``, with MANIFEST.json), every hash checked.

    ``path`` names the folder in errors. Used for folders on disk and for the copy that rank 0
    broadcasts to the other ranks of a distributed run.
    """
    folder = Path(path)
    raw = _verified_reader(files, folder)

    def tensors(name: str) -> dict[str, torch.Tensor]:
        return parse_tensors(raw(name), folder / name)

    def doc(name: str) -> dict[str, Any]:
        return parse_json(raw(name), folder / name)

    state = doc("state.json")
    rng_tensors = tensors("rng.safetensors")
    try:
        cuda = tuple(rng_tensors[f"cuda.{i}"] for i in range(state["rng"]["cuda"]))
        rng = RngState(state["rng"]["python"], state["rng"]["numpy"], rng_tensors["torch"], cuda)
        progress = Progress(**state["progress"])
        optimizer = _join_optimizer(tensors("optimizer.safetensors"), state["optimizer"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"state.json is incomplete: {exc!r}", file=folder) from exc
    return TrainingCheckpoint(
        progress=progress,
        settings=doc("config.json"),
        normalizer=doc("normalizer.json"),
        model=tensors("model.safetensors"),
        ema=tensors("ema.safetensors"),
        optimizer=optimizer,
        scheduler=state["scheduler"],
        scaler=state["scaler"],
        rng=rng,
    )
