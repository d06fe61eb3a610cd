"""``cc-motiongen train``: fresh start or resume, ``--smoke``, ``--export-only``, torchrun,
what to print and the exit status (a preempted run exits with 143). The run itself is
``training.run.train``."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import typer
import typer._click as click  # the click that typer's commands are built on

from cc_motiongen.commands.options import (
    ConfigOption,
    ExportOnlyOption,
    MaxStepsOption,
    ResumeOption,
    SmokeOption,
    TrainDataOption,
    TrainOutOption,
    echo,
    exit_with,
    settings_for,
)
from cc_motiongen.errors import ConfigError

if TYPE_CHECKING:
    from cc_motiongen.config import Settings
    from cc_motiongen.training.run import ResumeMode

RESUME_FLAGS: dict[str, ResumeMode] = {"latest": "required", "auto": "auto"}  # --resume [auto]


class ResumeCommand(typer.core.TyperCommand):
    """``--resume`` takes an optional value: a bare ``--resume`` becomes ``--resume=latest``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        fixed = [
            "--resume=latest" if arg == "--resume" and args[i + 1 : i + 2] != ["auto"] else arg
            for i, arg in enumerate(args)
        ]
        return super().parse_args(ctx, fixed)


def train_command(
    out: TrainOutOption,
    data: TrainDataOption = None,
    config: ConfigOption = None,
    smoke: SmokeOption = False,
    resume: ResumeOption = None,
    max_steps: MaxStepsOption = None,
    export_only: ExportOnlyOption = False,
) -> None:
    """Train the denoiser on a corpus; SIGTERM saves a checkpoint and exits with status 143.

    Under torchrun (several processes) it trains with DDP; only rank 0 logs and writes.
    """
    overrides = {"run": {"max_steps": max_steps}} if max_steps is not None else {}
    settings = settings_for(config, **overrides)
    outcome = run_train(out, data, settings, smoke=smoke, resume=resume, export_only=export_only)
    if outcome.message is not None:
        echo(outcome.message, err=outcome.to_stderr)
    if outcome.exit_code:
        exit_with(outcome.exit_code)


@dataclass(frozen=True)
class CommandOutcome:
    """What ``cc-motiongen train`` prints and its exit status."""

    exit_code: int
    message: str | None = None
    to_stderr: bool = False


def resume_mode(flag: str | None) -> ResumeMode:
    """``--resume`` (``latest``), ``--resume auto`` or none (``never``)."""
    if flag is None:
        return "never"
    if flag not in RESUME_FLAGS:
        raise ConfigError("bad --resume value", key="--resume", expected="auto", found=flag)
    return RESUME_FLAGS[flag]


def run_train(
    out: str,
    data_root: str | None,
    settings: Settings,
    *,
    smoke: bool = False,
    resume: str | None = None,
    export_only: bool = False,
) -> CommandOutcome:
    """``cc-motiongen train`` after parsing: export only, or train (under torchrun with DDP).

    Ranks other than 0 log errors only and print nothing; a preempted run exits with 143.
    """
    from cc_motiongen.device import resolve_device
    from cc_motiongen.distributed import distributed, quiet_unless_main
    from cc_motiongen.training.run import PREEMPTED_EXIT, export_run, smoke_settings, train

    mode = resume_mode(resume)
    quiet = quiet_unless_main()
    level = logging.ERROR if quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if export_only:
        return CommandOutcome(0, f"exported {export_run(out, settings)}")
    if data_root is None:
        raise ConfigError("train needs --data DIR|gs://bucket/prefix", key="--data")
    if smoke:
        settings = smoke_settings(settings)
    with distributed(settings.distributed, resolve_device(settings.device)) as dist:
        result = train(data_root, out, settings, resume=mode, dist=dist)
    if quiet:
        return CommandOutcome(PREEMPTED_EXIT if result.preempted else 0)
    if result.preempted:
        note = f"preempted: checkpoint {result.checkpoint} at step {result.step}"
        return CommandOutcome(PREEMPTED_EXIT, note, to_stderr=True)
    return CommandOutcome(
        0,
        f"trained to optimizer step {result.step} (epoch {result.epoch}, loss "
        f"{result.loss:.4f}); checkpoint {result.checkpoint}; model {result.model_dir}",
    )
