"""Exact resume: SIGKILL at any optimizer step (the seeded data order and per-sample draws it
rests on are pinned in test_data_order.py and test_train_data.py).

The end-to-end test trains in subprocesses through the real CLI, kills them with SIGKILL at
chosen optimizer steps (one of them inside a checkpoint write, two with gradient accumulation 2),
resumes, and compares every tensor of the final checkpoint with an uninterrupted run by exact
equality. The negative controls edit a checkpoint (data position, global RNG) and show that the
same comparison then fails, so the equality is not vacuous.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from cc_motiongen.checkpoint.folder import MANIFEST_NAME
from cc_motiongen.checkpoint.training import TrainingCheckpoint, latest_checkpoint, load_checkpoint
from faults import FAULT_ENV, FAULT_MARKER_ENV, cli_args
from tiny_model import write_config

FINAL_STEP = 12
KILL_TIMEOUT_S = 180.0

# ---------------------------------------------------------------- kill and resume


def _env(fault: str | None = None, marker: Path | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    env["OMP_NUM_THREADS"] = "1"
    env.pop(FAULT_ENV, None)
    if fault is not None:
        env[FAULT_ENV] = fault
        env[FAULT_MARKER_ENV] = str(marker)
    return env


def _train(corpus: Path, run: Path, config: Path, *extra: str, fault: str | None = None):
    marker = run.with_name(run.name + ".paused")
    env = _env(fault, marker)
    cmd = [sys.executable, *cli_args("train", "--data", str(corpus), "--out", str(run),
           "--config", str(config), *extra, env=env)]  # fmt: skip
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _finish(proc: subprocess.Popen) -> None:
    _, err = proc.communicate(timeout=KILL_TIMEOUT_S)
    assert proc.returncode == 0, err.decode()[-3000:]


def _kill_when_paused(proc: subprocess.Popen, marker: Path) -> None:
    deadline = time.monotonic() + KILL_TIMEOUT_S
    while not marker.exists():
        if proc.poll() is not None:
            raise AssertionError(f"run ended before the kill point: {proc.stderr.read()[-3000:]}")
        assert time.monotonic() < deadline, "the run never reached its kill point"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=KILL_TIMEOUT_S)
    assert proc.returncode == -signal.SIGKILL


def _all_tensors(ckpt: TrainingCheckpoint) -> dict[str, torch.Tensor]:
    tensors = {f"model.{k}": v for k, v in ckpt.model.items()}
    tensors |= {f"ema.{k}": v for k, v in ckpt.ema.items()}
    for pid, entry in ckpt.optimizer["state"].items():
        tensors |= {f"optimizer.{pid}.{k}": v for k, v in entry.items() if torch.is_tensor(v)}
    tensors["rng.torch"] = ckpt.rng.torch
    return tensors


def _differences(run_a: Path, run_b: Path) -> list[str]:
    """Names of the tensors (and records) of the final checkpoints that are not identical."""
    a = load_checkpoint(run_a / "checkpoints" / f"step-{FINAL_STEP:08d}")
    b = load_checkpoint(run_b / "checkpoints" / f"step-{FINAL_STEP:08d}")
    ta, tb = _all_tensors(a), _all_tensors(b)
    assert set(ta) == set(tb) and len(ta) > 10
    bad = [name for name in ta if not torch.equal(ta[name], tb[name])]
    for name in ("progress", "scheduler", "optimizer", "normalizer"):
        if name == "optimizer":
            same = a.optimizer["param_groups"] == b.optimizer["param_groups"]
        else:
            same = getattr(a, name) == getattr(b, name)
        bad += [] if same else [name]
    return bad


def _rewrite_manifest(folder: Path) -> None:
    manifest = json.loads((folder / MANIFEST_NAME).read_text())
    for name in manifest["files"]:
        data = (folder / name).read_bytes()
        manifest["files"][name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    (folder / MANIFEST_NAME).write_text(json.dumps(manifest))


def _copy_run_at(source: Path, target: Path, step: int) -> Path:
    folder = target / "checkpoints" / f"step-{step:08d}"
    shutil.copytree(source / "checkpoints" / folder.name, folder)
    return folder


def _forget_position(folder: Path) -> None:
    state = json.loads((folder / "state.json").read_text())
    assert state["progress"]["position"] > 0  # the checkpoint is inside an epoch
    state["progress"]["position"] = 0
    (folder / "state.json").write_text(json.dumps(state))
    _rewrite_manifest(folder)


def _forget_rng(folder: Path) -> None:
    torch.manual_seed(12345)
    save_file({"torch": torch.get_rng_state()}, str(folder / "rng.safetensors"))
    _rewrite_manifest(folder)


SCENARIOS = {  # name: (grad_accum, fault, resume flag)
    "step5": (1, "step:5:pause", "--resume"),
    "in_checkpoint9": (1, "checkpoint:9:pause", "--resume"),
    "accum2_step8": (2, "step:8:pause", "--resume"),
    "accum2_in_first_checkpoint": (2, "checkpoint:3:pause", "auto"),
}


@pytest.mark.slow
def test_sigkill_at_any_step_then_resume_is_bit_identical(corpus: Path, tmp_path: Path) -> None:
    configs = {
        accum: write_config(tmp_path / f"accum{accum}.yaml", training={"grad_accum": accum})
        for accum in (1, 2)
    }
    references = {accum: tmp_path / f"reference{accum}" for accum in (1, 2)}
    # wave 1: the uninterrupted runs and the runs that get killed, side by side
    procs = [_train(corpus, run, configs[accum]) for accum, run in references.items()]
    killed = {}
    for name, (accum, fault, _) in SCENARIOS.items():
        run = tmp_path / name
        killed[name] = (_train(corpus, run, configs[accum], fault=fault), run)
    for proc, run in killed.values():
        _kill_when_paused(proc, run.with_name(run.name + ".paused"))
    for proc in procs:
        _finish(proc)
    assert (tmp_path / "in_checkpoint9" / "checkpoints" / ".tmp-step-00000009").is_dir()
    assert latest_checkpoint(tmp_path / "in_checkpoint9").name == "step-00000006"
    assert latest_checkpoint(tmp_path / "accum2_in_first_checkpoint") is None
    # negative controls: the same resume from an edited copy of the reference's checkpoint 6
    _forget_position(_copy_run_at(references[1], tmp_path / "no_position", 6))
    _forget_rng(_copy_run_at(references[1], tmp_path / "no_rng", 6))
    # wave 2: resume everything
    resumed = []
    for name, (accum, _, flag) in SCENARIOS.items():
        extra = ["--resume", "auto"] if flag == "auto" else ["--resume"]
        resumed.append(_train(corpus, tmp_path / name, configs[accum], *extra))
    for name in ("no_position", "no_rng"):
        resumed.append(_train(corpus, tmp_path / name, configs[1], "--resume"))
    for proc in resumed:
        _finish(proc)
    for name, (accum, _, _) in SCENARIOS.items():
        assert _differences(references[accum], tmp_path / name) == [], name
    no_position = _differences(references[1], tmp_path / "no_position")
    no_rng = _differences(references[1], tmp_path / "no_rng")
    assert any(n.startswith("model.") for n in no_position), no_position
    assert "progress" in no_position
    assert any(n.startswith("model.") for n in no_rng) and "rng.torch" in no_rng, no_rng
    assert _differences(references[1], references[2]) != []  # accumulation changes the run


CONTEXT_UNET = {"context_dim": 8, "context_heads": 2, "context_layers": 1, "context_history": 2,
                "history_context": True}  # fmt: skip


@pytest.mark.slow
def test_sigkill_then_resume_of_a_context_model_is_bit_identical(corpus: Path, tmp_path) -> None:
    """The same exact resume for a model with history context: the context draws
    (dropout, jitter, label dropout) are functions of the sample key, and the ContextTransformer
    is part of the model, EMA and optimizer state that the checkpoint restores."""
    config = write_config(tmp_path / "context.yaml", unet=CONTEXT_UNET)
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    procs = [
        _train(corpus, reference, config),
        _train(corpus, killed, config, fault="step:5:pause"),
    ]
    _kill_when_paused(procs[1], killed.with_name(killed.name + ".paused"))
    _finish(procs[0])
    _finish(_train(corpus, killed, config, "--resume"))
    assert _differences(reference, killed) == []
    ckpt = load_checkpoint(reference / "checkpoints" / f"step-{FINAL_STEP:08d}")
    assert any(k.startswith("context.") for k in ckpt.model)
