"""Small training checkpoints for the checkpoint tests, and what an attacker would plant."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch

from cc_motiongen.checkpoint.folder import MANIFEST_NAME
from cc_motiongen.checkpoint.training import Progress, RngState, TrainingCheckpoint


def trained_pair(seed: int = 0) -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    """A tiny model after one AdamW step (so the optimizer has state)."""
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.SiLU(), torch.nn.Linear(8, 2))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.randn(5, 4)).square().mean().backward()
    opt.step()
    return model, opt


def training_checkpoint(
    step: int, model: torch.nn.Module, opt: torch.optim.Optimizer
) -> TrainingCheckpoint:
    return TrainingCheckpoint(
        progress=Progress(epoch=1, step=step, position=6, samples_seen=30),
        settings={"training": {"seed": 3}},
        normalizer={"motion_mean": [0.5, 1.25]},
        model=model.state_dict(),
        ema={k: v * 0.5 for k, v in model.state_dict().items()},
        optimizer=opt.state_dict(),
        scheduler={"last_epoch": step, "base_lrs": [1e-3]},
        scaler={},
        rng=RngState.capture(),
    )


def rewrite_manifest(folder: Path) -> None:
    """What an attacker who also edits the manifest would do: make the hashes match."""
    manifest = json.loads((folder / MANIFEST_NAME).read_text())
    for name in manifest["files"]:
        data = (folder / name).read_bytes()
        manifest["files"][name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    (folder / MANIFEST_NAME).write_text(json.dumps(manifest))


class Planted:
    """Unpickling this would create a file: the proof that nothing was executed is its absence."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {self.target}",))
