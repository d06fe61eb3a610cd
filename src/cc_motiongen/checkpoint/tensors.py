"""Tensors in a checkpoint folder: safetensors bytes in and out, and the unwrapped module state.

Tensors are stored with safetensors only (a header and raw buffers: reading executes nothing).
The state saved is always the bare module's, without the ``module.`` (DDP) or ``_orig_mod.``
(torch.compile) prefixes, so a checkpoint loads into a plain module with no key surgery.
"""

from __future__ import annotations

from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from cc_motiongen.errors import CheckpointError

WRAPPER_PREFIXES = ("module.", "_orig_mod.")
SAFETENSORS_HEADER_BYTES = 8
MAX_SAFETENSORS_HEADER = 100 * 2**20


def tensor_bytes(tensors: dict[str, torch.Tensor]) -> bytes:
    """A safetensors file of CPU, contiguous copies of ``tensors``."""
    plain = {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}
    return save_safetensors(plain)


def parse_tensors(data: bytes, file: Path) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file; anything else is refused before it is parsed."""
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


def check_unwrapped(tensors: dict[str, torch.Tensor], what: str) -> None:
    """Refuse a state dict whose keys carry a DDP / torch.compile wrapper prefix."""
    wrapped = [k for k in tensors if k.startswith(WRAPPER_PREFIXES)]
    if wrapped:
        raise CheckpointError(
            f"{what} state carries wrapper prefixes; save the unwrapped module",
            key=wrapped[0],
            expected="keys without " + " / ".join(WRAPPER_PREFIXES),
        )
