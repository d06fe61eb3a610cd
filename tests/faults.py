"""Test-only hooks in a real training process: kill or pause it at a chosen point, or dump
every rank's final weights.

The package has no test hooks; this launcher wraps some of its functions in the process it
starts (and, under torchrun, in every rank) and then runs the command-line interface::

    python tests/training/faults.py train --data ... --out ...   # for python -m cc_motiongen

``MOTIONGEN_TEST_FAULT=<where>:<step>`` kills the process with SIGKILL at that point: ``step``
right after optimizer step ``<step>`` (before that step's logging and checkpoint cadences),
``checkpoint`` / ``model`` inside a folder write after the data files and before the manifest,
``upload`` inside a bucket upload after the data files and before the manifest.
``<where>:<step>:pause`` instead writes the file named by ``MOTIONGEN_TEST_FAULT_MARKER`` and
waits there until a test deletes it (to go on) or kills the process, so that kill points and
signals are deterministic. ``MOTIONGEN_TEST_FAULT_RANK=<r>`` limits the fault to the process
whose torchrun ``RANK`` is ``r`` (default: any process).
``MOTIONGEN_TEST_STATE_DIR=<dir>``: every rank writes its final weights (those it holds when the
trainer finishes, before the last checkpoint) to ``<dir>/rank<r>.safetensors``, outside the run
folder, so that a test can compare the ranks of a torchrun job. Without either variable the
launcher is the plain CLI.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

FAULT_ENV = "MOTIONGEN_TEST_FAULT"
FAULT_MARKER_ENV = "MOTIONGEN_TEST_FAULT_MARKER"
FAULT_RANK_ENV = "MOTIONGEN_TEST_FAULT_RANK"
STATE_DUMP_ENV = "MOTIONGEN_TEST_STATE_DIR"
FAULT_POLL_S = 0.05
LAUNCHER = Path(__file__).resolve()


def fault_point(where: str, step: int) -> None:
    """Die, or pause, here when the fault variable names this point."""
    parts = os.environ.get(FAULT_ENV, "").split(":")
    if len(parts) < 2 or parts[0] != where or parts[1] != str(step):
        return
    rank = os.environ.get(FAULT_RANK_ENV)
    if rank is not None and rank != os.environ.get("RANK", "0"):
        return
    if parts[2:] != ["pause"]:
        os.kill(os.getpid(), signal.SIGKILL)
    marker = Path(os.environ.get(FAULT_MARKER_ENV) or os.devnull)
    if marker == Path(os.devnull):
        raise RuntimeError(f"{FAULT_ENV} pause needs {FAULT_MARKER_ENV}")
    marker.write_text(f"{where}:{step}\n", encoding="utf-8")
    while marker.exists():
        time.sleep(FAULT_POLL_S)


def _before(owner: Any, name: str, point: Callable[..., None]) -> None:
    """Replace ``owner.name`` by a wrapper that calls ``point(*args)`` first."""
    original = getattr(owner, name)

    @functools.wraps(original)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        point(*args, **kwargs)
        return original(*args, **kwargs)

    setattr(owner, name, wrapper)


def install() -> None:
    """Wrap the three fault points into this process's copy of the package."""
    from cc_motiongen.checkpoint import folder
    from cc_motiongen.training.cloud import BucketMirror
    from cc_motiongen.training.monitor import Monitor

    def after_step(monitor: Monitor, step: int) -> None:
        fault_point("step", step)

    def before_manifest(staging: Path, kind: str, step: int, files: Any) -> None:
        fault_point(kind, step)

    def before_upload(mirror: BucketMirror, rel: str, path: Path) -> None:
        if path.name == folder.MANIFEST_NAME:  # the data files are up, the manifest is next
            fault_point("upload", int(json.loads(path.read_bytes()).get("step", 0)))

    _before(Monitor, "advance", after_step)  # every rank, once per optimizer step, after it
    _before(folder, "write_manifest", before_manifest)
    _before(BucketMirror, "_upload", before_upload)


def install_state_dump(folder: Path) -> None:
    """Wrap the trainer's finish so that each rank first writes its weights into ``folder``."""
    from safetensors.torch import save_file

    from cc_motiongen.checkpoint.tensors import unwrapped_state
    from cc_motiongen.training.trainer import Trainer

    def dump(trainer: Trainer, *args: Any, **kwargs: Any) -> None:
        state = unwrapped_state(trainer.model)
        weights = {k: v.detach().cpu().contiguous() for k, v in state.items()}
        save_file(weights, str(folder / f"rank{trainer.dist.rank}.safetensors"))

    _before(Trainer, "_finish", dump)


def cli_args(*args: str, env: Mapping[str, str]) -> list[str]:
    """``cc-motiongen <args>`` as arguments of python (or torchrun): through this launcher when
    ``env`` names a fault or a state folder, else the plain ``-m cc_motiongen``."""
    if env.get(FAULT_ENV) or env.get(STATE_DUMP_ENV):
        return [str(LAUNCHER), *args]
    return ["-m", "cc_motiongen", *args]


if __name__ == "__main__":
    if os.environ.get(FAULT_ENV):
        install()
    if os.environ.get(STATE_DUMP_ENV):
        install_state_dump(Path(os.environ[STATE_DUMP_ENV]))
    from cc_motiongen.cli import main

    main()
