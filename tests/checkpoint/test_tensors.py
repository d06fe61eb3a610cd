"""Tensors in checkpoint folders: unwrapped state dicts, safetensors only."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from checkpoint_records import trained_pair, training_checkpoint

from cc_motiongen.checkpoint.tensors import parse_tensors, tensor_bytes, unwrapped_state
from cc_motiongen.checkpoint.training import TrainingCheckpoint, save_checkpoint
from cc_motiongen.errors import CheckpointError


def test_wrapped_module_is_saved_without_prefixes(tmp_path: Path) -> None:
    model, opt = trained_pair()

    class Wrapper(torch.nn.Module):  # stands in for DDP's ``.module``
        def __init__(self, inner: torch.nn.Module) -> None:
            super().__init__()
            self.module = inner

    assert set(unwrapped_state(Wrapper(model))) == set(model.state_dict())
    bad = training_checkpoint(1, model, opt)
    bad = TrainingCheckpoint(**{**vars(bad), "model": Wrapper(model).state_dict()})
    with pytest.raises(CheckpointError, match="prefixes"):
        save_checkpoint(tmp_path, bad, keep_last=2)


def test_safetensors_round_trip_and_a_bad_header_is_refused() -> None:
    tensors = {"w": torch.arange(6.0).reshape(2, 3), "b": torch.tensor([1, 2], dtype=torch.int64)}
    back = parse_tensors(tensor_bytes(tensors), Path("x.safetensors"))
    assert set(back) == {"w", "b"} and all(torch.equal(back[k], v) for k, v in tensors.items())
    huge = (2**40).to_bytes(8, "little") + b"{}"  # a header longer than the file
    with pytest.raises(CheckpointError, match="bad header") as info:
        parse_tensors(huge, Path("x.safetensors"))
    assert info.value.file == "x.safetensors"
