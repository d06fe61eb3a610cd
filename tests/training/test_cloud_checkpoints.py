"""Checkpoints in a bucket, against the GCS emulator on 127.0.0.1 with the real clients.

The mirror goes through gcsfs with anonymous credentials (``NO_GCE_CHECK=true``,
``STORAGE_EMULATOR_HOST``), and the tests look at the bucket with google-cloud-storage: the
uploads, listings and downloads below are real HTTP requests. The end-to-end test kills a
training run inside an upload (data files sent, manifest not yet), resumes a second run from
the bucket into an empty folder and compares it with an uninterrupted run by exact equality.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from cc_motiongen.checkpoint.exported import export_model
from cc_motiongen.checkpoint.folder import MANIFEST_NAME
from cc_motiongen.checkpoint.training import (
    Progress,
    RngState,
    TrainingCheckpoint,
    load_checkpoint,
    save_checkpoint,
)
from cc_motiongen.config import CloudConfig, load_settings
from cc_motiongen.errors import CheckpointError, ConfigError
from cc_motiongen.training.cloud import BucketMirror, RunLocation, run_location
from cc_motiongen.training.run import checkpoint_to_resume, export_run
from faults import FAULT_ENV, FAULT_MARKER_ENV, cli_args
from gcs_emulator import create_bucket, gcs_emulator, storage_client
from tiny_model import write_config

BUCKET = "ckpt"
RUN_TIMEOUT_S = 300
STEP = "checkpoints/step-{:08d}"

# ---------------------------------------------------------------- helpers


def _checkpoint(step: int, seed: int = 0) -> TrainingCheckpoint:
    torch.manual_seed(seed + step)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.SiLU(), torch.nn.Linear(8, 2))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.randn(5, 4)).square().mean().backward()
    opt.step()
    return TrainingCheckpoint(
        progress=Progress(epoch=0, step=step, position=2 * step, samples_seen=2 * step),
        settings={"training": {"seed": seed}},
        normalizer={"motion_mean": [0.5]},
        model=model.state_dict(),
        ema=model.state_dict(),
        optimizer=opt.state_dict(),
        scheduler={"last_epoch": step},
        scaler={},
        rng=RngState.capture(),
    )


def _mirror(local: Path, prefix: str = "runs/a", keep_last: int = 2) -> BucketMirror:
    return BucketMirror(RunLocation(local, BUCKET, prefix), keep_last=keep_last)


def _objects(prefix: str) -> dict[str, object]:
    """``{name relative to prefix: blob}`` of every object under ``prefix/``."""
    blobs = storage_client(os.environ["STORAGE_EMULATOR_HOST"]).list_blobs(
        BUCKET, prefix=prefix + "/"
    )
    return {b.name[len(prefix) + 1 :]: b for b in blobs}


def _copy_objects(source: str, target: str, *, skip: str | None = None, corrupt: str = "") -> None:
    bucket = storage_client(os.environ["STORAGE_EMULATOR_HOST"]).bucket(BUCKET)
    for rel, blob in _objects(source).items():
        if rel == skip:
            continue
        data = blob.download_as_bytes()
        if rel == corrupt:
            data = bytes([data[0] ^ 0xFF]) + data[1:]  # same size, other content
        bucket.blob(f"{target}/{rel}").upload_from_string(data)


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


# ---------------------------------------------------------------- upload


def test_folders_upload_with_the_manifest_last_and_the_bucket_keeps_the_newest(
    tmp_path: Path,
) -> None:
    run = tmp_path / "run"
    with gcs_emulator() as host:
        create_bucket(host, BUCKET)
        mirror = _mirror(run)
        for step in (1, 2, 3):
            save_checkpoint(run, _checkpoint(step), keep_last=2, storage=mirror)
        ckpt = _checkpoint(3)
        export_model(
            run / "model", weights=ckpt.ema, settings={}, normalizer={}, step=3, storage=mirror
        )
        objects = _objects("runs/a")
        folders = {name.rsplit("/", 1)[0] for name in objects}
        assert folders == {STEP.format(2), STEP.format(3), "model"}  # step 1 pruned
        for folder in folders:
            blobs = {n.rsplit("/", 1)[1]: b for n, b in objects.items() if n.startswith(folder)}
            local = _tree(run / folder)
            assert set(blobs) == set(local) and MANIFEST_NAME in blobs
            created = {n: int(b.generation) for n, b in blobs.items()}  # time-ordered, in ns
            manifest = created.pop(MANIFEST_NAME)
            assert manifest > max(created.values())  # the manifest was uploaded last
            assert {n: b.download_as_bytes() for n, b in blobs.items()} == local
        assert sorted(p.name for p in (run / "checkpoints").iterdir()) == [
            "step-00000002",
            "step-00000003",
        ]


def test_an_upload_meeting_other_content_fails_and_a_retry_of_its_own_goes_on(
    tmp_path: Path,
) -> None:
    # Uploads are create-only: what a create finds in place is either its own first try, which
    # had landed before a retry (the bytes are the file's: done), or another job's object.
    with gcs_emulator() as host:
        create_bucket(host, BUCKET)
        run, rel = tmp_path / "run", STEP.format(1)
        mirror = _mirror(run)
        save_checkpoint(run, _checkpoint(1), keep_last=2, storage=mirror)
        uploaded = _objects("runs/a")
        mirror._upload(rel, run / rel / "model.safetensors")
        other = tmp_path / "model.safetensors"
        other.write_bytes(_tree(run / rel)["model.safetensors"][::-1])  # same size, other bytes
        with pytest.raises(CheckpointError, match="another job writes to this prefix") as info:
            mirror._upload(rel, other)
        assert info.value.file == f"gs://{BUCKET}/runs/a/{rel}/model.safetensors"
        after = _objects("runs/a")
        assert {n: b.generation for n, b in after.items()} == {
            n: b.generation for n, b in uploaded.items()
        }  # nothing was rewritten


# ---------------------------------------------------------------- resume


def test_resume_takes_the_newest_complete_valid_checkpoint_of_the_bucket(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with gcs_emulator() as host:
        create_bucket(host, BUCKET)
        source = tmp_path / "source"
        for step in (2, 3):
            save_checkpoint(source, _checkpoint(step), keep_last=2, storage=_mirror(source))
        # step 5: data files but no manifest (an upload cut off); step 4: a corrupted file
        _copy_objects(f"runs/a/{STEP.format(3)}", f"runs/a/{STEP.format(5)}", skip=MANIFEST_NAME)
        _copy_objects(
            f"runs/a/{STEP.format(3)}", f"runs/a/{STEP.format(4)}", corrupt="ema.safetensors"
        )
        fresh = tmp_path / "fresh"
        mirror = _mirror(fresh)
        with caplog.at_level("WARNING"):
            chosen = checkpoint_to_resume(fresh, "required", mirror)
        assert chosen == fresh / STEP.format(3)
        assert _tree(chosen) == _tree(source / STEP.format(3))
        assert load_checkpoint(chosen).progress.step == 3
        assert "step-00000005: no manifest" in caplog.text
        assert "step-00000004" in caplog.text and "differs from the manifest" in caplog.text
        assert not (fresh / STEP.format(4)).exists() and not (fresh / STEP.format(5)).exists()
        with pytest.raises(CheckpointError, match="already holds checkpoints") as info:
            checkpoint_to_resume(tmp_path / "empty", "never", _mirror(tmp_path / "empty"))
        assert "gs://ckpt/runs/a/checkpoints" in str(info.value)


def test_a_local_checkpoint_wins_only_when_it_is_newer(tmp_path: Path) -> None:
    with gcs_emulator() as host:
        create_bucket(host, BUCKET)
        source = tmp_path / "source"
        save_checkpoint(source, _checkpoint(3), keep_last=2, storage=_mirror(source))
        bucket_copy = _tree(source / STEP.format(3))
        # the same checkpoint locally: used as it is, nothing downloaded
        same = source / STEP.format(3)
        inode = same.stat().st_ino
        assert _mirror(source).newest(same) == same and same.stat().st_ino == inode
        # a newer local checkpoint wins
        newer = tmp_path / "newer"
        save_checkpoint(newer, _checkpoint(7), keep_last=2)
        assert _mirror(newer).newest(newer / STEP.format(7)) == newer / STEP.format(7)
        # an older one loses: the bucket's step 3 is downloaded beside it
        older = tmp_path / "older"
        save_checkpoint(older, _checkpoint(1), keep_last=2)
        assert _mirror(older).newest(older / STEP.format(1)) == older / STEP.format(3)
        # at the same step with other content, the bucket's copy replaces the local one
        other = tmp_path / "other"
        save_checkpoint(other, _checkpoint(3, seed=9), keep_last=2)
        assert _tree(other / STEP.format(3)) != bucket_copy
        assert _mirror(other).newest(other / STEP.format(3)) == other / STEP.format(3)
        assert _tree(other / STEP.format(3)) == bucket_copy


def test_a_missing_bucket_fails_loudly_and_names_it(tmp_path: Path) -> None:
    with gcs_emulator():
        mirror = BucketMirror(RunLocation(tmp_path, "no-such-bucket", "runs/x"), keep_last=2)
        with pytest.raises(CheckpointError, match="not found") as info:
            checkpoint_to_resume(tmp_path, "auto", mirror)
        assert "gs://no-such-bucket/runs/x/checkpoints" in str(info.value)
        with pytest.raises(CheckpointError, match="gs://no-such-bucket/runs/x/checkpoints/step"):
            save_checkpoint(tmp_path, _checkpoint(1), keep_last=2, storage=mirror)


def test_export_only_writes_the_model_of_the_buckets_newest_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with gcs_emulator() as host:
        create_bucket(host, BUCKET)
        source = tmp_path / "source"
        for step in (4, 5):
            save_checkpoint(source, _checkpoint(step), keep_last=2, storage=_mirror(source))
        model = export_run("gs://ckpt/runs/a", load_settings())
        assert model == run_location("gs://ckpt/runs/a", CloudConfig()).local / "model"
        remote = {n: b.download_as_bytes() for n, b in _objects("runs/a").items()}
        assert remote["model/model.safetensors"] == (model / "model.safetensors").read_bytes()
        ema = load_file(str(model / "model.safetensors"))
        expected = load_checkpoint(source / STEP.format(5)).ema
        assert all(torch.equal(ema[k], expected[k]) for k in expected)


def test_the_run_location_comes_from_out_or_the_settings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    plain = run_location("run", CloudConfig())
    assert plain == RunLocation(Path("run"), None, "cc-motiongen")
    mirrored = run_location("run", CloudConfig(gcs_bucket="b-1", gcs_prefix="/jobs/a/"))
    assert mirrored.url("model") == "gs://b-1/jobs/a/model"
    remote = run_location("gs://b-1/jobs/a", CloudConfig())
    assert remote.local == tmp_path / "cc_motiongen" / "runs" / "b-1" / "jobs" / "a"
    assert (remote.bucket, remote.prefix) == ("b-1", "jobs/a")
    with pytest.raises(ConfigError, match="disagree"):
        run_location("gs://b-1/jobs/a", CloudConfig(gcs_bucket="other"))
    with pytest.raises(ConfigError, match="without gs://"):
        run_location("run", CloudConfig(gcs_bucket="gs://b-1"))
    with pytest.raises(ConfigError, match="'..'"):
        run_location("gs://b-1/jobs/../a", CloudConfig())


# ---------------------------------------------------------------- end to end


def _env(host: str, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    env.pop(FAULT_ENV, None)
    env.update(OMP_NUM_THREADS="1", STORAGE_EMULATOR_HOST=host, NO_GCE_CHECK="true")
    return {**env, **extra}


def _start(corpus: Path, out: str, config: Path, env: dict[str, str], *extra: str):
    cmd = [sys.executable, *cli_args("train", "--data", str(corpus), "--out", out, "--config",
           str(config), *extra, env=env)]  # fmt: skip
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> str:
    _, err = proc.communicate(timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, err[-3000:]
    return err


def _kill_when_paused(proc: subprocess.Popen, marker: Path) -> None:
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while not marker.exists():
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "the run never reached its kill point"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=RUN_TIMEOUT_S)


def _tensors(path: Path) -> dict[str, torch.Tensor]:
    ckpt = load_checkpoint(path)
    out = {f"model.{k}": v for k, v in ckpt.model.items()}
    out |= {f"ema.{k}": v for k, v in ckpt.ema.items()}
    for pid, entry in ckpt.optimizer["state"].items():
        out |= {f"opt.{pid}.{k}": v for k, v in entry.items() if torch.is_tensor(v)}
    return out | {"rng.torch": ckpt.rng.torch}


@pytest.mark.slow
def test_a_run_uploads_and_a_run_resumed_from_the_bucket_matches_an_uninterrupted_one(
    corpus: Path, tmp_path: Path
) -> None:
    config = write_config(tmp_path / "tiny.yaml")  # checkpoints every 3 steps, 12 steps
    marker = tmp_path / "paused"
    with gcs_emulator(mode="process") as host:
        create_bucket(host, BUCKET)
        bucket_env = {"CCMG_CLOUD__GCS_BUCKET": BUCKET}
        uninterrupted = _start(
            corpus,
            str(tmp_path / "full"),
            config,
            _env(host, **bucket_env, CCMG_CLOUD__GCS_PREFIX="runs/full"),
        )
        killed_env = _env(host, XDG_CACHE_HOME=str(tmp_path / "cache"))
        killed_env.update({FAULT_ENV: "upload:9:pause", FAULT_MARKER_ENV: str(marker)})
        killed = _start(corpus, "gs://ckpt/runs/cut", config, killed_env)
        _kill_when_paused(killed, marker)
        _finish(uninterrupted)
        cut = _objects("runs/cut")
        assert f"{STEP.format(9)}/model.safetensors" in cut  # the data files were uploaded ...
        assert f"{STEP.format(9)}/{MANIFEST_NAME}" not in cut  # ... but not the manifest
        assert f"{STEP.format(6)}/{MANIFEST_NAME}" in cut
        # a second run, in an empty folder, continues from the bucket's step 6
        resumed_env = _env(host, **bucket_env, CCMG_CLOUD__GCS_PREFIX="runs/cut")
        err = _finish(
            _start(corpus, str(tmp_path / "resumed"), config, resumed_env, "--resume", "auto")
        )
        assert "resuming from gs://ckpt/runs/cut/checkpoints/step-00000006" in err
        assert "step-00000009: no manifest" in err
        final = STEP.format(12)
        full, resumed = _tensors(tmp_path / "full" / final), _tensors(tmp_path / "resumed" / final)
        assert set(full) == set(resumed) and len(full) > 10
        assert [k for k in full if not torch.equal(full[k], resumed[k])] == []
        for name, prefix in (("full", "runs/full"), ("resumed", "runs/cut")):
            objects = _objects(prefix)
            assert {n.rsplit("/", 1)[0] for n in objects} == {
                STEP.format(6),
                STEP.format(9),
                STEP.format(12),
                "model",
            }
            for rel in (final, "model"):
                local = _tree(tmp_path / name / rel)
                remote = {n.rsplit("/", 1)[1]: b for n, b in objects.items() if n.startswith(rel)}
                assert {n: b.download_as_bytes() for n, b in remote.items()} == local


@pytest.mark.slow
def test_smoke_trains_into_the_bucket_that_out_names(corpus: Path, tmp_path: Path) -> None:
    # The README's cloud path: no cloud.* setting, so the prefix is --out's and not the default.
    with gcs_emulator(mode="process") as host:
        create_bucket(host, BUCKET)
        env = _env(host, XDG_CACHE_HOME=str(tmp_path / "cache"), CCMG_RUN__MAX_STEPS="2")
        cmd = [sys.executable, "-m", "cc_motiongen", "train", "--data", str(corpus), "--out",
               f"gs://{BUCKET}/run1", "--smoke"]  # fmt: skip
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = proc.communicate(timeout=RUN_TIMEOUT_S)
        assert proc.returncode == 0, err.decode()[-3000:]
        assert b"trained to optimizer step 2" in out
        objects = _objects("run1")
        assert f"{STEP.format(2)}/{MANIFEST_NAME}" in objects
        assert f"model/{MANIFEST_NAME}" in objects
        local = tmp_path / "cache" / "cc_motiongen" / "runs" / BUCKET / "run1"
        assert (
            objects["model/model.safetensors"].download_as_bytes()
            == (local / "model" / "model.safetensors").read_bytes()
        )
