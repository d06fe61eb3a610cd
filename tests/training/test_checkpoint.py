"""Checkpoint folder format: round trip, atomicity, pruning, strict JSON, refusal of pickles."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import random
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from cc_motiongen.checkpoint import (
    FAULT_ENV,
    MANIFEST_NAME,
    Progress,
    RngState,
    TrainingCheckpoint,
    export_model,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    load_model,
    save_checkpoint,
    unwrapped_state,
)
from cc_motiongen.config import load_settings, settings_to_dict
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.errors import CheckpointError
from cc_motiongen.model.unet import build_denoiser


def _trained_pair(seed: int = 0) -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.SiLU(), torch.nn.Linear(8, 2))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.randn(5, 4)).square().mean().backward()
    opt.step()
    return model, opt


def _checkpoint(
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


def _rewrite_manifest(folder: Path) -> None:
    """What an attacker who also edits the manifest would do: make the hashes match."""
    manifest = json.loads((folder / MANIFEST_NAME).read_text())
    for name in manifest["files"]:
        data = (folder / name).read_bytes()
        manifest["files"][name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    (folder / MANIFEST_NAME).write_text(json.dumps(manifest))


def test_round_trip_restores_every_tensor_and_optimizer_state(tmp_path: Path) -> None:
    model, opt = _trained_pair()
    path = save_checkpoint(tmp_path, _checkpoint(7, model, opt), keep_last=2)
    assert path.name == "step-00000007"
    loaded = load_checkpoint(path)
    assert loaded.progress == Progress(epoch=1, step=7, position=6, samples_seen=30)
    assert loaded.settings == {"training": {"seed": 3}}
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.model[key], value)
        assert torch.equal(loaded.ema[key], value * 0.5)
    fresh_model, _ = _trained_pair(seed=1)
    fresh = torch.optim.AdamW(fresh_model.parameters(), lr=1e-3)
    fresh.load_state_dict(loaded.optimizer)
    for pid, entry in opt.state_dict()["state"].items():
        for name, value in entry.items():
            assert torch.equal(fresh.state_dict()["state"][pid][name], value)
    assert fresh.param_groups[0]["lr"] == opt.param_groups[0]["lr"]


def test_rng_state_round_trip_reproduces_the_next_draws(tmp_path: Path) -> None:
    model, opt = _trained_pair()
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    path = save_checkpoint(tmp_path, _checkpoint(1, model, opt), keep_last=2)
    expected = (random.random(), np.random.rand(), torch.rand(3))
    random.seed(9)
    np.random.seed(9)
    torch.manual_seed(9)
    load_checkpoint(path).rng.restore()
    again = (random.random(), np.random.rand(), torch.rand(3))
    assert expected[:2] == again[:2] and torch.equal(expected[2], again[2])


def test_keep_last_prunes_the_oldest_valid_checkpoints(tmp_path: Path) -> None:
    model, opt = _trained_pair()
    for step in (2, 4, 6, 8):
        save_checkpoint(tmp_path, _checkpoint(step, model, opt), keep_last=2)
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step-00000006", "step-00000008"]


def test_folder_without_manifest_is_ignored_by_resume(tmp_path: Path) -> None:
    model, opt = _trained_pair()
    save_checkpoint(tmp_path, _checkpoint(3, model, opt), keep_last=2)
    newer = save_checkpoint(tmp_path, _checkpoint(5, model, opt), keep_last=3)
    (newer / MANIFEST_NAME).unlink()
    assert latest_checkpoint(tmp_path).name == "step-00000003"
    with pytest.raises(CheckpointError, match="MANIFEST"):
        load_checkpoint(newer)


def test_killed_inside_a_checkpoint_write_leaves_the_previous_one_intact(tmp_path: Path) -> None:
    script = textwrap.dedent(
        f"""
        import sys, torch
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_checkpoint import _checkpoint, _trained_pair
        from cc_motiongen.checkpoint import save_checkpoint
        model, opt = _trained_pair()
        save_checkpoint({str(tmp_path)!r}, _checkpoint(1, model, opt), keep_last=2)
        save_checkpoint({str(tmp_path)!r}, _checkpoint(2, model, opt), keep_last=2)
        """
    )
    env = {**os.environ, FAULT_ENV: "checkpoint:2"}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    assert (tmp_path / "checkpoints" / ".tmp-step-00000002").is_dir()
    assert not (tmp_path / "checkpoints" / "step-00000002").exists()
    assert latest_checkpoint(tmp_path).name == "step-00000001"
    assert load_checkpoint(latest_checkpoint(tmp_path)).progress.step == 1


class _Planted:
    """Unpickling this would create a file: the proof that nothing was executed is its absence."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (os.system, (f"touch {self.target}",))


@pytest.mark.parametrize(
    "name", ["model.safetensors", "optimizer.safetensors", "rng.safetensors", "state.json"]
)
@pytest.mark.parametrize("manifest_too", [False, True])
def test_planted_pickle_is_refused_and_never_executed(
    tmp_path: Path, name: str, manifest_too: bool
) -> None:
    model, opt = _trained_pair()
    folder = save_checkpoint(tmp_path / "run", _checkpoint(1, model, opt), keep_last=2)
    target = tmp_path / "pwned"
    (folder / name).write_bytes(pickle.dumps(_Planted(target)))
    if manifest_too:
        _rewrite_manifest(folder)
    with pytest.raises(CheckpointError, match="manifest|safetensors|JSON") as info:
        load_checkpoint(folder)
    assert name in str(info.value)
    assert not target.exists()


def test_non_finite_json_is_refused(tmp_path: Path) -> None:
    model, opt = _trained_pair()
    folder = save_checkpoint(tmp_path, _checkpoint(1, model, opt), keep_last=2)
    state = json.loads((folder / "state.json").read_text())
    state["scaler"] = {"scale": float("nan")}
    (folder / "state.json").write_text(json.dumps(state))
    _rewrite_manifest(folder)
    with pytest.raises(CheckpointError, match="strict JSON"):
        load_checkpoint(folder)


def test_wrapped_module_is_saved_without_prefixes(tmp_path: Path) -> None:
    model, opt = _trained_pair()

    class Wrapper(torch.nn.Module):  # stands in for DDP's ``.module``
        def __init__(self, inner: torch.nn.Module) -> None:
            super().__init__()
            self.module = inner

    assert set(unwrapped_state(Wrapper(model))) == set(model.state_dict())
    bad = _checkpoint(1, model, opt)
    bad = TrainingCheckpoint(**{**vars(bad), "model": Wrapper(model).state_dict()})
    with pytest.raises(CheckpointError, match="prefixes"):
        save_checkpoint(tmp_path, bad, keep_last=2)


def _export_tiny(folder: Path) -> torch.nn.Module:
    settings = load_settings(
        unet={"base_channels": 8, "channel_mults": [1], "attention_levels": [], "norm_groups": 4}
    )
    torch.manual_seed(0)
    denoiser = build_denoiser(settings.unet)
    norm = Normalizer(np.zeros(25), np.ones(25), np.zeros(163), np.ones(163))
    export_model(
        folder,
        weights=denoiser.state_dict(),
        settings=settings_to_dict(settings),
        normalizer=norm.to_dict(),
        step=4,
    )
    return denoiser


def test_exported_model_loads_and_a_re_export_replaces_it(tmp_path: Path) -> None:
    folder = tmp_path / "run" / "model"
    _export_tiny(folder)
    denoiser = _export_tiny(folder)  # the second export replaces the first atomically
    loaded = load_model(tmp_path / "run")
    assert loaded.step == 4 and loaded.source == folder
    for key, value in denoiser.state_dict().items():
        assert torch.equal(loaded.denoiser.state_dict()[key], value)
    assert sorted(p.name for p in folder.parent.iterdir()) == ["model"]


@pytest.mark.parametrize("manifest_too", [False, True])
def test_load_model_refuses_a_planted_pickle(tmp_path: Path, manifest_too: bool) -> None:
    folder = tmp_path / "model"
    _export_tiny(folder)
    target = tmp_path / "pwned"
    (folder / "model.safetensors").write_bytes(pickle.dumps(_Planted(target)))
    if manifest_too:
        _rewrite_manifest(folder)
    with pytest.raises(CheckpointError, match="model.safetensors"):
        load_model(folder)
    assert not target.exists()


def test_load_model_explains_what_it_looked_for(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no model found"):
        load_model(tmp_path)
