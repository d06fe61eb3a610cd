"""torchrun / DDP training on CPU (gloo): the global batch split over ranks, parity with one
process, rank 0 alone writing, and a killed rank taking the job down.

The end-to-end tests launch real processes with ``python -m torch.distributed.run --standalone
--nproc_per_node 2`` (torchrun) and ``OMP_NUM_THREADS=1``; every rank dumps its final weights
through the test launcher's ``MOTIONGEN_TEST_STATE_DIR`` hook (tests/faults.py, outside the
run folder).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from cc_motiongen.checkpoint.training import load_checkpoint
from cc_motiongen.config import load_settings
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.distributed import (
    DistContext,
    pack_files,
    torchrun_world,
    unpack_files,
)
from cc_motiongen.errors import ConfigError, DistributedError
from cc_motiongen.training.data_order import STREAM_TRAIN, sample_seed
from cc_motiongen.training.train_data import prepare_train_data
from faults import FAULT_ENV, FAULT_RANK_ENV, STATE_DUMP_ENV, cli_args
from tiny_model import TINY, write_config

RUN_TIMEOUT_S = 300
KILLED_JOB_BOUND_S = 120  # the job must end this soon after a rank dies (it takes ~10 s)
FINAL = "step-00000012"

# ---------------------------------------------------------------- the global batch over ranks


def test_the_global_batch_must_split_evenly_over_the_ranks() -> None:
    ctx = DistContext(rank=1, world_size=3, backend="gloo")
    assert ctx.local_batch(6) == 2 and not ctx.is_main and ctx.enabled
    with pytest.raises(ConfigError, match="multiple of 3"):
        ctx.local_batch(4)
    assert DistContext().local_batch(5) == 5 and not DistContext().enabled


def test_torchrun_variables_decide_between_ddp_and_one_process() -> None:
    env = {"RANK": "1", "WORLD_SIZE": "2", "LOCAL_RANK": "1", "MASTER_ADDR": "127.0.0.1"}
    assert torchrun_world(env) is None  # MASTER_PORT missing: not a torchrun launch
    assert torchrun_world({**env, "MASTER_PORT": "29500"}) == (1, 2, 1)
    assert torchrun_world({}) is None
    with pytest.raises(DistributedError, match="RANK < WORLD_SIZE"):
        torchrun_world({**env, "MASTER_PORT": "29500", "RANK": "2"})


def test_broadcast_file_sets_pack_and_unpack_exactly() -> None:
    files = {"MANIFEST.json": b"{}", "empty": b"", "model.safetensors": bytes(range(256)) * 3}
    assert unpack_files(pack_files(files)) == files
    assert list(unpack_files(pack_files(files))) == list(files)  # order kept
    with pytest.raises(DistributedError, match="truncated"):
        unpack_files(pack_files(files)[:-1])


def test_a_rank_can_take_rank_0s_normalisation_statistics(corpus: Path) -> None:
    data = prepare_train_data(str(corpus), load_settings(**TINY))
    doc = data.normalizer.to_dict()
    shifted = Normalizer.from_dict({**doc, "motion_mean": [m + 1.0 for m in doc["motion_mean"]]})
    other = data.with_normalizer(shifted)
    key = (1, sample_seed(0, STREAM_TRAIN, 0, 1))
    std = torch.as_tensor(data.normalizer.motion_std)[:, None]  # (25, 1)
    expected = data.train[key]["motion"] - 1.0 / std  # (x - mean - 1) / std
    torch.testing.assert_close(other.train[key]["motion"], expected, rtol=1e-5, atol=1e-5)
    assert other.normalizer is shifted and other.val is not None
    assert torch.equal(other.train[key]["noise"], data.train[key]["noise"])  # same draws


# ---------------------------------------------------------------- real torchrun jobs


def _env(dump: Path | None = None, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    for name in (FAULT_ENV, FAULT_RANK_ENV, STATE_DUMP_ENV):
        env.pop(name, None)
    env["OMP_NUM_THREADS"] = "1"
    if dump is not None:
        dump.mkdir(parents=True, exist_ok=True)
        env[STATE_DUMP_ENV] = str(dump)
    return {**env, **extra}


def _train_cmd(
    corpus: Path, run: Path, config: Path, ranks: int | None, env: dict[str, str]
) -> list[str]:
    launcher = [sys.executable]
    if ranks is not None:
        launcher += ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(ranks)]
    return [*launcher, *cli_args("train", "--data", str(corpus), "--out", str(run), "--config",
            str(config), env=env)]  # fmt: skip


def _start(cmd: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _assert_close_to(weights: dict[str, torch.Tensor], single: dict[str, torch.Tensor]) -> None:
    """Equal within float tolerance: two ranks only change the order of summation."""
    for key, ref in single.items():
        torch.testing.assert_close(weights[key], ref, rtol=1e-4, atol=1e-5, msg=key)


def _files(run: Path) -> list[str]:
    """Every file of a run folder (TensorBoard event files by folder: names hold a pid)."""
    names = [p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file()]
    return sorted("tensorboard/events" if n.startswith("tensorboard/") else n for n in names)


@pytest.mark.slow
def test_two_ranks_match_one_process_and_only_rank_0_writes(corpus: Path, tmp_path: Path) -> None:
    # global batch 4: two ranks of 2; no model dropout (it draws from each rank's global RNG)
    config = write_config(tmp_path / "tiny.yaml", unet={"dropout": 0.0}, training={"batch_size": 4})
    two, one = tmp_path / "two", tmp_path / "one"
    env2, env1 = _env(tmp_path / "dump2"), _env(tmp_path / "dump1")
    jobs = [
        _start(_train_cmd(corpus, two, config, 2, env2), env2),
        _start(_train_cmd(corpus, one, config, None, env1), env1),
    ]
    outputs = [job.communicate(timeout=RUN_TIMEOUT_S) for job in jobs]
    for job, (_, err) in zip(jobs, outputs, strict=True):
        assert job.returncode == 0, err[-3000:]
    assert outputs[0][0].count("trained to optimizer step 12") == 1  # rank 1 printed nothing
    rank0 = load_file(str(tmp_path / "dump2" / "rank0.safetensors"))
    rank1 = load_file(str(tmp_path / "dump2" / "rank1.safetensors"))
    single = load_file(str(tmp_path / "dump1" / "rank0.safetensors"))
    assert set(rank0) == set(rank1) == set(single) and len(rank0) > 10
    assert all(torch.equal(rank0[k], rank1[k]) for k in rank0)  # DDP kept the ranks identical
    saved = load_checkpoint(two / "checkpoints" / FINAL)
    assert all(torch.equal(saved.model[k], rank0[k]) for k in rank0)  # rank 0 saved its weights
    _assert_close_to(rank0, single)
    halfway = load_checkpoint(one / "checkpoints" / "step-00000006").model
    moved = max(float((single[k] - halfway[k]).abs().max()) for k in single)
    assert moved > 1e-3  # the last six steps moved the weights far beyond the tolerance
    reference = load_checkpoint(one / "checkpoints" / FINAL)
    assert saved.progress == reference.progress  # the same global samples were consumed
    # rank 0 alone wrote: the same files as the single process, one TensorBoard event file
    assert _files(two) == _files(one)
    assert len(list((two / "tensorboard").iterdir())) == 1 and "model/MANIFEST.json" in _files(two)
    # two ranks resume the single process's checkpoint 6 (rank 0 reads it and broadcasts it)
    resumed = tmp_path / "resumed"
    shutil.copytree(
        one / "checkpoints" / "step-00000006", resumed / "checkpoints" / "step-00000006"
    )
    env3 = _env(tmp_path / "dump3")
    job = _start([*_train_cmd(corpus, resumed, config, 2, env3), "--resume"], env3)
    _, err = job.communicate(timeout=RUN_TIMEOUT_S)
    assert job.returncode == 0, err[-3000:]
    again = [load_file(str(tmp_path / "dump3" / f"rank{r}.safetensors")) for r in (0, 1)]
    assert all(torch.equal(again[0][k], again[1][k]) for k in again[0])
    _assert_close_to(again[0], single)  # and continue like the single process


@pytest.mark.slow
def test_a_killed_rank_ends_the_job_with_a_nonzero_status(corpus: Path, tmp_path: Path) -> None:
    config = write_config(tmp_path / "tiny.yaml", training={"batch_size": 4})
    env = _env(
        None, **{FAULT_ENV: "step:3", FAULT_RANK_ENV: "1", "CCMG_DISTRIBUTED__TIMEOUT_S": "30"}
    )
    job = _start(_train_cmd(corpus, tmp_path / "run", config, 2, env), env)
    try:
        _, err = job.communicate(timeout=KILLED_JOB_BOUND_S)
    except subprocess.TimeoutExpired:
        job.kill()
        job.communicate()
        raise AssertionError(f"the job did not end within {KILLED_JOB_BOUND_S} s") from None
    assert job.returncode != 0
    # the survivor says why: it saw the collective fail, or torchrun's SIGTERM came first
    said = re.findall(r"rank 0 of 2: (a collective operation failed|ended by SIGTERM)", err)
    assert said, err[-3000:]
    assert "Signal 9 (SIGKILL)" in err  # torchrun names the root cause: rank 1 was killed


def test_sigterm_outside_the_training_loop_says_which_rank_it_ended() -> None:
    script = (
        "import os, signal, time\n"
        "from cc_motiongen.distributed import DistContext, _say_why_on_sigterm\n"
        "_say_why_on_sigterm(DistContext(rank=1, world_size=3, backend='gloo'))\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "time.sleep(5)\n"
        "print('still running')\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == -15, done.stderr  # ended as SIGTERM ends a process
    assert done.stderr.startswith("error: rank 1 of 3: ended by SIGTERM"), done.stderr
    assert "still running" not in done.stdout
