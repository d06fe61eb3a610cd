"""Run ``python -m cc_motiongen`` as a user would: a real subprocess, no CCMG_* leaking in."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def cli(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    env["OMP_NUM_THREADS"] = "1"
    return subprocess.run(
        [sys.executable, "-m", "cc_motiongen", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )
