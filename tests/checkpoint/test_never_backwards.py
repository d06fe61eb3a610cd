"""Checkpoints never go backwards silently: ``--export-only`` refuses to replace an exported
model with older weights, ``--resume`` names each damaged checkpoint it skips, and a run whose
every checkpoint is damaged stops with an error instead of starting over on top of them."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from checkpoint_records import trained_pair, training_checkpoint

from cc_motiongen.checkpoint.exported import MODEL_DIR, export_latest, exported_step
from cc_motiongen.checkpoint.folder import MANIFEST_NAME
from cc_motiongen.checkpoint.training import newest_intact, save_checkpoint
from cc_motiongen.errors import CheckpointError
from cc_motiongen.training.run import checkpoint_to_resume


def _run(root: Path, steps: tuple[int, ...]) -> Path:
    model, opt = trained_pair()
    for step in steps:
        save_checkpoint(root, training_checkpoint(step, model, opt), keep_last=5)
    return root


def _damage(folder: Path, how: str) -> None:
    if how == "manifest":
        (folder / MANIFEST_NAME).unlink()
    else:  # same size, other bytes: only the SHA-256 tells
        data = bytearray((folder / "ema.safetensors").read_bytes())
        data[-1] ^= 0xFF
        (folder / "ema.safetensors").write_bytes(bytes(data))


@pytest.mark.parametrize("how", ["manifest", "content"])
def test_export_only_refuses_older_weights_over_a_newer_model(tmp_path: Path, how: str) -> None:
    run = _run(tmp_path / "run", (10, 20))
    assert exported_step(export_latest(run)) == 20
    _damage(run / "checkpoints" / "step-00000020", how)
    warned: list[str] = []
    with pytest.raises(CheckpointError, match="newer weights") as info:
        export_latest(run, warn=warned.append)
    assert "step 10" in str(info.value) and str(run / MODEL_DIR) in str(info.value)
    assert exported_step(run / MODEL_DIR) == 20  # the newer model is still there
    assert len(warned) == 1 and "step-00000020" in warned[0]


def test_export_of_the_same_or_a_newer_step_is_allowed(tmp_path: Path) -> None:
    run = _run(tmp_path / "run", (10,))
    export_latest(run)
    assert exported_step(export_latest(run)) == 10  # a re-export of the same step
    _run(run, (30,))
    assert exported_step(export_latest(run)) == 30


@pytest.mark.parametrize("how", ["manifest", "content"])
def test_resume_names_each_damaged_checkpoint_it_skips(
    tmp_path: Path, how: str, caplog: pytest.LogCaptureFixture
) -> None:
    run = _run(tmp_path / "run", (1, 2, 3))
    for step in (2, 3):
        _damage(run / "checkpoints" / f"step-0000000{step}", how)
    with caplog.at_level(logging.WARNING):
        chosen = checkpoint_to_resume(run, "required")
    assert chosen is not None and chosen.name == "step-00000001"
    skipped = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert [("step-00000003" in m, "step-00000002" in m) for m in skipped] == [
        (True, False),
        (False, True),
    ]


@pytest.mark.parametrize("mode", ["auto", "required", "never"])
def test_with_every_checkpoint_damaged_no_mode_starts_over(tmp_path: Path, mode: str) -> None:
    run = _run(tmp_path / "run", (1, 2))
    for step in (1, 2):
        _damage(run / "checkpoints" / f"step-0000000{step}", "manifest")
    with pytest.raises(CheckpointError, match="every checkpoint .* is damaged") as info:
        checkpoint_to_resume(run, mode)  # type: ignore[arg-type]
    assert "step-00000002, step-00000001" in str(info.value)  # newest first
    assert newest_intact(run, lambda line: None) == (
        None,
        [run / "checkpoints" / "step-00000002", run / "checkpoints" / "step-00000001"],
    )


def test_a_run_without_checkpoints_still_starts_fresh_with_auto(tmp_path: Path) -> None:
    assert checkpoint_to_resume(tmp_path / "new", "auto") is None
