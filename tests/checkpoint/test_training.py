"""Training checkpoints: round trip, RNG states, pruning, atomicity, refusal of pickles."""

from __future__ import annotations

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
from checkpoint_records import Planted, rewrite_manifest, trained_pair, training_checkpoint

from cc_motiongen.checkpoint.folder import MANIFEST_NAME
from cc_motiongen.checkpoint.training import (
    Progress,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from cc_motiongen.errors import CheckpointError
from faults import FAULT_ENV

TESTS = Path(__file__).resolve().parents[1]


def test_round_trip_restores_every_tensor_and_optimizer_state(tmp_path: Path) -> None:
    model, opt = trained_pair()
    path = save_checkpoint(tmp_path, training_checkpoint(7, model, opt), keep_last=2)
    assert path.name == "step-00000007"
    loaded = load_checkpoint(path)
    assert loaded.progress == Progress(epoch=1, step=7, position=6, samples_seen=30)
    assert loaded.settings == {"training": {"seed": 3}}
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.model[key], value)
        assert torch.equal(loaded.ema[key], value * 0.5)
    fresh_model, _ = trained_pair(seed=1)
    fresh = torch.optim.AdamW(fresh_model.parameters(), lr=1e-3)
    fresh.load_state_dict(loaded.optimizer)
    for pid, entry in opt.state_dict()["state"].items():
        for name, value in entry.items():
            assert torch.equal(fresh.state_dict()["state"][pid][name], value)
    assert fresh.param_groups[0]["lr"] == opt.param_groups[0]["lr"]


def test_rng_state_round_trip_reproduces_the_next_draws(tmp_path: Path) -> None:
    model, opt = trained_pair()
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    path = save_checkpoint(tmp_path, training_checkpoint(1, model, opt), keep_last=2)
    expected = (random.random(), np.random.rand(), torch.rand(3))
    random.seed(9)
    np.random.seed(9)
    torch.manual_seed(9)
    load_checkpoint(path).rng.restore()
    again = (random.random(), np.random.rand(), torch.rand(3))
    assert expected[:2] == again[:2] and torch.equal(expected[2], again[2])


def test_keep_last_prunes_the_oldest_valid_checkpoints(tmp_path: Path) -> None:
    model, opt = trained_pair()
    for step in (2, 4, 6, 8):
        save_checkpoint(tmp_path, training_checkpoint(step, model, opt), keep_last=2)
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step-00000006", "step-00000008"]


def test_folder_without_manifest_is_ignored_by_resume(tmp_path: Path) -> None:
    model, opt = trained_pair()
    save_checkpoint(tmp_path, training_checkpoint(3, model, opt), keep_last=2)
    newer = save_checkpoint(tmp_path, training_checkpoint(5, model, opt), keep_last=3)
    (newer / MANIFEST_NAME).unlink()
    assert latest_checkpoint(tmp_path).name == "step-00000003"
    with pytest.raises(CheckpointError, match="MANIFEST"):
        load_checkpoint(newer)


def test_killed_inside_a_checkpoint_write_leaves_the_previous_one_intact(tmp_path: Path) -> None:
    script = textwrap.dedent(
        f"""
        import sys
        sys.path[:0] = [{str(TESTS)!r}, {str(Path(__file__).parent)!r}]
        import faults
        from checkpoint_records import trained_pair, training_checkpoint
        from cc_motiongen.checkpoint.training import save_checkpoint
        faults.install()
        model, opt = trained_pair()
        save_checkpoint({str(tmp_path)!r}, training_checkpoint(1, model, opt), keep_last=2)
        save_checkpoint({str(tmp_path)!r}, training_checkpoint(2, model, opt), keep_last=2)
        """
    )
    env = {**os.environ, FAULT_ENV: "checkpoint:2"}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    assert (tmp_path / "checkpoints" / ".tmp-step-00000002").is_dir()
    assert not (tmp_path / "checkpoints" / "step-00000002").exists()
    assert latest_checkpoint(tmp_path).name == "step-00000001"
    assert load_checkpoint(latest_checkpoint(tmp_path)).progress.step == 1


@pytest.mark.parametrize(
    "name", ["model.safetensors", "optimizer.safetensors", "rng.safetensors", "state.json"]
)
@pytest.mark.parametrize("manifest_too", [False, True])
def test_planted_pickle_is_refused_and_never_executed(
    tmp_path: Path, name: str, manifest_too: bool
) -> None:
    model, opt = trained_pair()
    folder = save_checkpoint(tmp_path / "run", training_checkpoint(1, model, opt), keep_last=2)
    target = tmp_path / "pwned"
    (folder / name).write_bytes(pickle.dumps(Planted(target)))
    if manifest_too:
        rewrite_manifest(folder)
    with pytest.raises(CheckpointError, match="manifest|safetensors|JSON") as info:
        load_checkpoint(folder)
    assert name in str(info.value)
    assert not target.exists()


def test_non_finite_json_is_refused(tmp_path: Path) -> None:
    model, opt = trained_pair()
    folder = save_checkpoint(tmp_path, training_checkpoint(1, model, opt), keep_last=2)
    state = json.loads((folder / "state.json").read_text())
    state["scaler"] = {"scale": float("nan")}
    (folder / "state.json").write_text(json.dumps(state))
    rewrite_manifest(folder)
    with pytest.raises(CheckpointError, match="strict JSON"):
        load_checkpoint(folder)
