"""``cc-motiongen train`` end to end in subprocesses: resume modes, --smoke, SIGTERM, scripts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from cc_motiongen.checkpoint.training import latest_checkpoint
from faults import FAULT_ENV, FAULT_MARKER_ENV, cli_args
from tiny_model import write_config

REPO = Path(__file__).resolve().parents[2]
TIMEOUT_S = 300


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    env.pop(FAULT_ENV, None)
    return {**env, "OMP_NUM_THREADS": "1", **extra}


def _start(*args: str, **env: str) -> subprocess.Popen:
    full = _env(**env)
    cmd = [sys.executable, *cli_args("train", *args, env=full)]
    return subprocess.Popen(
        cmd, env=full, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _done(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=TIMEOUT_S)
    return proc.returncode, out, err


@pytest.mark.slow
def test_resume_needs_a_checkpoint_and_auto_starts_fresh(corpus: Path, tmp_path: Path) -> None:
    config = write_config(tmp_path / "tiny.yaml")
    common = ("--data", str(corpus), "--config", str(config))
    nothing = _start(*common, "--out", str(tmp_path / "empty"), "--resume")
    fresh = _start(*common, "--out", str(tmp_path / "auto"), "--resume", "auto", "--max-steps", "4")
    code, _, err = _done(nothing)
    assert code == 2 and "no valid checkpoint to resume from" in err
    assert latest_checkpoint(tmp_path / "empty") is None  # never a silent fresh start
    code, out, err = _done(fresh)
    assert code == 0, err
    assert "optimizer step 4" in out and latest_checkpoint(tmp_path / "auto").name.endswith("4")
    again = _start(*common, "--out", str(tmp_path / "auto"))
    code, _, err = _done(again)
    assert code == 2 and "already holds checkpoints" in err


@pytest.mark.slow
def test_smoke_runs_the_steps_set_in_the_environment(corpus: Path, tmp_path: Path) -> None:
    run = tmp_path / "smoke"
    proc = _start("--data", str(corpus), "--out", str(run), "--smoke", CCMG_RUN__MAX_STEPS="7")
    code, out, err = _done(proc)
    assert code == 0, err
    assert "optimizer step 7" in out
    assert [p.name for p in (run / "checkpoints").iterdir()] == ["step-00000007"]
    events = EventAccumulator(str(run / "tensorboard"))
    events.Reload()
    assert [e.step for e in events.Scalars("train/loss")] == list(range(1, 8))
    assert "sample/abs_max" in events.Tags()["scalars"]
    config = json.loads((run / "model" / "config.json").read_text())
    assert config["unet"]["base_channels"] == 16 and config["unet"]["audio_channels"] == 163
    check = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "test_model.py"), str(run), "--frames", "32"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert check.returncode == 0, check.stderr
    report = json.loads(check.stdout)
    assert report["ok"] and report["shape"] == [2, 25, 32] and report["step"] == 7


@pytest.mark.slow
def test_sigterm_writes_a_checkpoint_and_exits_143(corpus: Path, tmp_path: Path) -> None:
    config = write_config(tmp_path / "tiny.yaml")
    run, marker = tmp_path / "run", tmp_path / "paused"
    common = ("--data", str(corpus), "--out", str(run), "--config", str(config))
    proc = _start(*common, **{FAULT_ENV: "step:5:pause", FAULT_MARKER_ENV: str(marker)})
    deadline = time.monotonic() + TIMEOUT_S
    while not marker.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)  # arrives inside optimizer step 5
    marker.unlink()  # let the paused step finish
    code, _, err = _done(proc)
    assert code == 143, err
    assert latest_checkpoint(run).name == "step-00000005"  # not a checkpoint_every step
    assert not (run / "model").exists()
    code, out, err = _done(_start(*common, "--resume"))
    assert code == 0, err
    assert "optimizer step 12" in out


def test_scripts_train_is_the_train_command() -> None:
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "train.py"), "--help"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert proc.returncode == 0 and "--resume" in proc.stdout and "--smoke" in proc.stdout
