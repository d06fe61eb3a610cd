"""Checkpoints and exported models: one folder format, never unpickled (paper 10.4; DESIGN 6).

A training checkpoint is a folder ``RUN/checkpoints/step-XXXXXXXX/``::

    model.safetensors      the unwrapped denoiser (no ``module.`` / ``_orig_mod.`` prefixes)
    ema.safetensors        EMA weights (what inference uses)
    optimizer.safetensors  optimizer state tensors, keys ``state.<param>.<name>``
    rng.safetensors        torch CPU and CUDA generator states (uint8)
    state.json             schema version, progress, scheduler, scaler, the non-tensor optimizer
                           state and the Python / NumPy RNG states
    config.json            ``settings_to_dict(settings)``
    normalizer.json        the normalisation statistics of the training split
    MANIFEST.json          size and SHA-256 of every file above, written last

An exported model (``RUN/model/``) holds ``model.safetensors`` (EMA weights), ``config.json``,
``normalizer.json`` and ``MANIFEST.json``. Both are written into a staging folder
``.tmp-<name>`` beside the final one, fsynced, and renamed; a folder without a valid manifest is
ignored. Loading reads tensors with safetensors and everything else as strict JSON, so nothing
from a checkpoint is ever executed. Inference imports this module, never the trainer.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors
from torch import Tensor

from cc_motiongen.config import Settings, settings_from_dict
from cc_motiongen.errors import CheckpointError

SCHEMA_VERSION = 1
MANIFEST_NAME = "MANIFEST.json"
CHECKPOINTS_DIR = "checkpoints"
MODEL_DIR = "model"
STEP_PREFIX = "step-"
STEP_DIGITS = 8
STAGING_PREFIX = ".tmp-"
RETIRED_PREFIX = ".old-"
KIND_CHECKPOINT = "checkpoint"
KIND_MODEL = "model"
CHECKPOINT_FILES = (
    "model.safetensors",
    "ema.safetensors",
    "optimizer.safetensors",
    "rng.safetensors",
    "state.json",
    "config.json",
    "normalizer.json",
)
MODEL_FILES = ("model.safetensors", "config.json", "normalizer.json")
WRAPPER_PREFIXES = ("module.", "_orig_mod.")
SAFETENSORS_HEADER_BYTES = 8
MAX_SAFETENSORS_HEADER = 100 * 2**20
_FILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_STEP_NAME = re.compile(rf"^{STEP_PREFIX}(\d{{{STEP_DIGITS}}})$")

# Test-only fault injection, deliberately outside the settings (and outside the CCMG_ prefix):
# ``MOTIONGEN_TEST_FAULT=<where>:<step>`` kills the process with SIGKILL at that point (``where``
# is ``step``, right after an optimizer step, ``checkpoint``, inside a checkpoint write after
# the data files and before the manifest, or ``upload``, inside a bucket upload after the data
# files and before the manifest). ``<where>:<step>:pause`` instead writes the file named by
# ``MOTIONGEN_TEST_FAULT_MARKER`` and waits there until a test deletes it (to go on) or kills the
# process, so that kill points and signals are deterministic. ``MOTIONGEN_TEST_FAULT_RANK=<r>``
# limits the fault to the process whose torchrun ``RANK`` is ``r`` (default: any process).
FAULT_ENV = "MOTIONGEN_TEST_FAULT"
FAULT_MARKER_ENV = "MOTIONGEN_TEST_FAULT_MARKER"
FAULT_RANK_ENV = "MOTIONGEN_TEST_FAULT_RANK"
FAULT_POLL_S = 0.05


def fault_point(where: str, step: int) -> None:
    """Die, or pause, here when the test-only fault variable names this point."""
    parts = os.environ.get(FAULT_ENV, "").split(":")
    if len(parts) < 2 or parts[0] != where or parts[1] != str(step):
        return
    rank = os.environ.get(FAULT_RANK_ENV)
    if rank is not None and rank != os.environ.get("RANK", "0"):
        return
    if parts[2:] != ["pause"]:
        os.kill(os.getpid(), signal.SIGKILL)
    marker = Path(os.environ.get(FAULT_MARKER_ENV) or os.devnull)
    if marker == Path(os.devnull):
        raise RuntimeError(f"{FAULT_ENV} pause needs {FAULT_MARKER_ENV}")
    marker.write_text(f"{where}:{step}\n", encoding="utf-8")
    while marker.exists():
        time.sleep(FAULT_POLL_S)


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


@dataclass(frozen=True)
class LoadedModel:
    """A denoiser ready for sampling, with its diffusion, settings and normalisation."""

    denoiser: torch.nn.Module
    diffusion: torch.nn.Module
    settings: Settings
    normalizer: Any  # cc_motiongen.data.normalize.Normalizer
    step: int = 0
    source: Path | None = None


# ---------------------------------------------------------------- storage


class CheckpointStorage(Protocol):
    """Where finished folders go. Local now; a cloud mirror can wrap it (upload after commit)."""

    def commit(self, staging: Path, final: Path) -> None: ...

    def remove(self, final: Path) -> None: ...


class LocalStorage:
    """Atomic local commit: fsync the staged folder, rename it into place, fsync the parent."""

    def commit(self, staging: Path, final: Path) -> None:
        _fsync_dir(staging)
        retired = final.with_name(RETIRED_PREFIX + final.name)
        if final.exists():  # re-export of the model, or a step re-written after a resume
            shutil.rmtree(retired, ignore_errors=True)
            os.rename(final, retired)
        os.rename(staging, final)
        _fsync_dir(final.parent)
        shutil.rmtree(retired, ignore_errors=True)

    def remove(self, final: Path) -> None:
        shutil.rmtree(final, ignore_errors=True)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_file(path: Path, data: bytes) -> dict[str, Any]:
    with open(path, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


# ---------------------------------------------------------------- strict JSON and tensors


def _json_bytes(doc: Any) -> bytes:
    return json.dumps(doc, allow_nan=False, indent=1, sort_keys=True).encode("utf-8")


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"non-finite constant {name} is not strict JSON")


def _parse_json(data: bytes, file: str | Path) -> dict[str, Any]:
    try:
        doc = json.loads(data.decode("utf-8"), parse_constant=_refuse_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise CheckpointError(
            f"not a strict JSON file ({exc}); it may have been replaced or corrupted", file=file
        ) from exc
    if not isinstance(doc, dict):
        raise CheckpointError("JSON file must hold an object", file=file, found=type(doc).__name__)
    return doc


def _tensor_bytes(tensors: dict[str, torch.Tensor]) -> bytes:
    plain = {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}
    return save_safetensors(plain)


def _parse_tensors(data: bytes, file: Path) -> dict[str, torch.Tensor]:
    header = int.from_bytes(data[:SAFETENSORS_HEADER_BYTES], "little")
    if len(data) < SAFETENSORS_HEADER_BYTES or header > min(MAX_SAFETENSORS_HEADER, len(data)):
        raise CheckpointError(
            "not a safetensors file (bad header); refusing to read it, nothing was executed",
            file=file,
            expected="safetensors",
            found=f"first bytes {data[:8]!r}",
        )
    try:
        return load_safetensors(data)
    except (SafetensorError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"not a valid safetensors file: {exc}", file=file) from exc


def unwrapped_state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """State dict of the bare module under DDP (``.module``) and torch.compile (``._orig_mod``)."""
    while True:
        inner = getattr(module, "module", None) or getattr(module, "_orig_mod", None)
        if not isinstance(inner, torch.nn.Module):
            break
        module = inner
    return dict(module.state_dict())


def _check_unwrapped(tensors: dict[str, torch.Tensor], what: str) -> None:
    wrapped = [k for k in tensors if k.startswith(WRAPPER_PREFIXES)]
    if wrapped:
        raise CheckpointError(
            f"{what} state carries wrapper prefixes; save the unwrapped module",
            key=wrapped[0],
            expected="keys without " + " / ".join(WRAPPER_PREFIXES),
        )


# ---------------------------------------------------------------- optimizer flattening


def _split_optimizer(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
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
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        _, pid, name = key.split(".", 2)
        state.setdefault(int(pid), {})[name] = value
    for pid, entry in doc["scalars"].items():
        state.setdefault(int(pid), {}).update(entry)
    return {"state": state, "param_groups": doc["param_groups"]}


# ---------------------------------------------------------------- manifest


def _manifest(kind: str, step: int, files: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {"schema_version": SCHEMA_VERSION, "kind": kind, "step": step, "files": files}


def parse_manifest(data: bytes, path: str | Path, kind: str | None = None) -> dict[str, Any]:
    """Parse and check a manifest document: schema, kind, the required files and their names.

    ``path`` only names the manifest in errors (a local file or a ``gs://`` object).
    """
    doc = _parse_json(data, path)
    if doc.get("schema_version") != SCHEMA_VERSION:
        raise CheckpointError(
            "unsupported checkpoint schema",
            file=path,
            key="schema_version",
            expected=SCHEMA_VERSION,
            found=doc.get("schema_version"),
        )
    allowed = (KIND_CHECKPOINT, KIND_MODEL) if kind is None else (kind,)
    if doc.get("kind") not in allowed:
        raise CheckpointError(
            "wrong folder kind", file=path, expected=" or ".join(allowed), found=doc.get("kind")
        )
    required = CHECKPOINT_FILES if doc.get("kind") == KIND_CHECKPOINT else MODEL_FILES
    files = doc.get("files")
    if not isinstance(files, dict) or not set(required) <= set(files):
        raise CheckpointError("manifest does not list every file", file=path, expected=required)
    for name, info in files.items():
        bad_info = not isinstance(info, dict) or not isinstance(info.get("sha256"), str)
        if not _FILE_NAME.match(name) or name == MANIFEST_NAME or bad_info:
            raise CheckpointError("manifest names an invalid file", file=path, found=name)
    return doc


def read_manifest(folder: Path, kind: str | None = None) -> dict[str, Any]:
    """Parse and check a folder's manifest: schema, kind, file names and sizes (not hashes)."""
    path = folder / MANIFEST_NAME
    if not path.is_file():
        raise CheckpointError("folder has no MANIFEST.json (incomplete write?)", file=folder)
    doc = parse_manifest(path.read_bytes(), path, kind)
    for name, info in doc["files"].items():
        target = folder / name
        if target.is_symlink() or not target.is_file():
            raise CheckpointError("file listed in the manifest is missing", file=target)
        if target.stat().st_size != info.get("bytes"):
            raise CheckpointError(
                "file size differs from the manifest",
                file=target,
                expected=info.get("bytes"),
                found=target.stat().st_size,
            )
    return doc


def _read_verified(folder: Path, manifest: dict[str, Any], name: str) -> bytes:
    return _verified(folder / name, (folder / name).read_bytes(), manifest)


def _verified(path: Path, data: bytes, manifest: dict[str, Any]) -> bytes:
    """``data`` of the file ``path`` if its SHA-256 is the manifest's, else a CheckpointError."""
    name = path.name
    digest = hashlib.sha256(data).hexdigest()
    expected = manifest["files"][name]["sha256"]
    if digest != expected:
        raise CheckpointError(
            "file content differs from the manifest (replaced or corrupted); refusing to load",
            file=path,
            key="sha256",
            expected=expected,
            found=digest,
        )
    return data


def _write_folder(
    final: Path, kind: str, step: int, payload: dict[str, bytes], storage: CheckpointStorage
) -> Path:
    """Stage every file (fsynced), then the manifest, then commit the folder atomically."""
    staging = final.with_name(STAGING_PREFIX + final.name)
    shutil.rmtree(staging, ignore_errors=True)  # left by a write that was killed
    staging.mkdir(parents=True)
    files = {name: _write_file(staging / name, data) for name, data in payload.items()}
    fault_point(kind, step)
    _write_file(staging / MANIFEST_NAME, _json_bytes(_manifest(kind, step, files)))
    storage.commit(staging, final)
    return final


# ---------------------------------------------------------------- training checkpoints


def step_folder_name(step: int) -> str:
    return f"{STEP_PREFIX}{step:0{STEP_DIGITS}d}"


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Valid checkpoint folders of a run (manifest present and consistent), oldest first."""
    root = Path(run_dir) / CHECKPOINTS_DIR
    if not root.is_dir():
        return []
    found = []
    for child in root.iterdir():
        match = _STEP_NAME.match(child.name)
        if not match or not child.is_dir():
            continue  # staging (.tmp-) and retired (.old-) folders are never resumed from
        try:
            read_manifest(child, KIND_CHECKPOINT)
        except CheckpointError:
            continue
        found.append((int(match.group(1)), child))
    return [path for _, path in sorted(found)]


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest valid checkpoint of a run folder, or None."""
    valid = list_checkpoints(run_dir)
    return valid[-1] if valid else None


def save_checkpoint(
    run_dir: str | Path,
    ckpt: TrainingCheckpoint,
    *,
    keep_last: int,
    storage: CheckpointStorage | None = None,
) -> Path:
    """Write ``RUN/checkpoints/step-XXXXXXXX`` atomically and keep the newest ``keep_last``."""
    storage = storage or LocalStorage()
    _check_unwrapped(ckpt.model, "model")
    _check_unwrapped(ckpt.ema, "EMA")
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
    payload = {
        "model.safetensors": _tensor_bytes(ckpt.model),
        "ema.safetensors": _tensor_bytes(ckpt.ema),
        "optimizer.safetensors": _tensor_bytes(opt_tensors),
        "rng.safetensors": _tensor_bytes(rng_tensors),
        "state.json": _json_bytes(state),
        "config.json": _json_bytes(ckpt.settings),
        "normalizer.json": _json_bytes(ckpt.normalizer),
    }
    final = Path(run_dir) / CHECKPOINTS_DIR / step_folder_name(ckpt.progress.step)
    _write_folder(final, KIND_CHECKPOINT, ckpt.progress.step, payload, storage)
    for old in list_checkpoints(run_dir)[:-keep_last]:
        storage.remove(old)
    return final


def verify_folder(folder: Path, kind: str | None = None) -> dict[str, Any]:
    """The manifest of ``folder`` after checking every listed file's size and SHA-256."""
    manifest = read_manifest(folder, kind)
    for name in manifest["files"]:
        _read_verified(folder, manifest, name)
    return manifest


def read_checkpoint_files(path: str | Path) -> dict[str, bytes]:
    """The raw files of a checkpoint folder, manifest included (see checkpoint_from_files)."""
    folder = Path(path)
    manifest = read_manifest(folder, KIND_CHECKPOINT)
    names = [*manifest["files"], MANIFEST_NAME]
    return {name: (folder / name).read_bytes() for name in names}


def load_checkpoint(path: str | Path) -> TrainingCheckpoint:
    """Read a checkpoint folder, verifying every hash; never unpickles anything."""
    return checkpoint_from_files(read_checkpoint_files(path), path)


def checkpoint_from_files(files: dict[str, bytes], path: str | Path) -> TrainingCheckpoint:
    """A checkpoint from its raw files (``name -> bytes``, with MANIFEST.json), every hash checked.

    ``path`` names the folder in errors. Used for folders on disk and for the copy that rank 0
    broadcasts to the other ranks of a distributed run.
    """
    folder = Path(path)
    if MANIFEST_NAME not in files:
        raise CheckpointError("checkpoint has no MANIFEST.json (incomplete write?)", file=folder)
    manifest = parse_manifest(files[MANIFEST_NAME], folder / MANIFEST_NAME, KIND_CHECKPOINT)

    def raw(name: str) -> bytes:
        if name not in files:
            raise CheckpointError("file listed in the manifest is missing", file=folder / name)
        return _verified(folder / name, files[name], manifest)

    def tensors(name: str) -> dict[str, torch.Tensor]:
        return _parse_tensors(raw(name), folder / name)

    def doc(name: str) -> dict[str, Any]:
        return _parse_json(raw(name), folder / name)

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


# ---------------------------------------------------------------- exported models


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
    _check_unwrapped(weights, "model")
    payload = {
        "model.safetensors": _tensor_bytes(weights),
        "config.json": _json_bytes(settings),
        "normalizer.json": _json_bytes(normalizer),
    }
    return _write_folder(Path(out_dir), KIND_MODEL, step, payload, storage or LocalStorage())


def export_latest(run_dir: str | Path, *, storage: CheckpointStorage | None = None) -> Path:
    """Export ``RUN/model`` from the EMA weights of the run's latest valid checkpoint."""
    latest = latest_checkpoint(run_dir)
    if latest is None:
        raise CheckpointError("no valid checkpoint to export", file=Path(run_dir) / CHECKPOINTS_DIR)
    ckpt = load_checkpoint(latest)
    return export_model(
        Path(run_dir) / MODEL_DIR,
        weights=ckpt.ema,
        settings=ckpt.settings,
        normalizer=ckpt.normalizer,
        step=ckpt.progress.step,
        storage=storage,
    )


def _resolve_model_source(path: Path) -> tuple[Path, str]:
    """(folder, weights file): an exported model, a checkpoint, or a run folder."""
    if (path / MANIFEST_NAME).is_file():
        kind = read_manifest(path).get("kind")
        return path, "model.safetensors" if kind == KIND_MODEL else "ema.safetensors"
    if (path / MODEL_DIR / MANIFEST_NAME).is_file():
        return path / MODEL_DIR, "model.safetensors"
    latest = latest_checkpoint(path)
    if latest is None:
        raise CheckpointError(
            "no model found: expected an exported model folder (with MANIFEST.json), a run "
            "folder with model/ or a valid checkpoints/step-* folder",
            file=path,
        )
    return latest, "ema.safetensors"


def load_model(path: str | Path, *, device: str = "cpu") -> LoadedModel:
    """Load a denoiser for inference from ``RUN/model``, a checkpoint, or a run folder.

    A run folder uses ``RUN/model`` when present, else the EMA weights of its latest valid
    checkpoint. Weights are verified against the manifest and read with safetensors only.
    """
    from cc_motiongen.data.normalize import Normalizer
    from cc_motiongen.model.diffusion import GaussianDiffusion
    from cc_motiongen.model.unet import build_denoiser

    folder, weights_name = _resolve_model_source(Path(path))
    manifest = read_manifest(folder)
    config = _read_verified(folder, manifest, "config.json")
    settings = settings_from_dict(_parse_json(config, folder / "config.json"))
    norm_doc = _parse_json(
        _read_verified(folder, manifest, "normalizer.json"), folder / "normalizer.json"
    )
    weights = _parse_tensors(_read_verified(folder, manifest, weights_name), folder / weights_name)
    denoiser = build_denoiser(settings.unet)
    try:
        denoiser.load_state_dict(weights, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(
            f"weights do not fit the stored unet config: {exc}", file=folder / weights_name
        ) from exc
    diffusion = GaussianDiffusion(settings.diffusion)
    return LoadedModel(
        denoiser=denoiser.to(device).eval(),
        diffusion=diffusion.to(device),
        settings=settings,
        normalizer=Normalizer.from_dict(norm_doc),
        step=int(manifest.get("step", 0)),
        source=folder,
    )
