"""End the command-line process without the interpreter's teardown.

When a command has done its work, CPython's finalisation frees the objects of every loaded
module one by one; with torch, SciPy and matplotlib loaded that takes longer than most of the
command's steps (docs/inference.md, "The wait"), after the last file is written, while the user
waits for the prompt. :func:`leave` does what the teardown does that anyone can observe: it
waits for the process's other (non-daemon) threads, runs the ``atexit`` handlers (logging's
flush, multiprocessing's reaping of its children, temporary folders, torch's own), flushes
stdout and stderr, and then ends the process with ``os._exit``, leaving the memory to the
operating system. Only the console entry point calls it, and only when the process is the
command (:func:`is_the_command`); importing the package never does.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
from pathlib import Path

FLUSH_FAILED = 120  # CPython's exit status when flushing the standard streams fails at exit
SCRIPT_NAMES = ("cc-motiongen", "cc-motiongen-script.py")  # the installed console script


def is_the_command() -> bool:
    """Whether this process runs ``cc-motiongen`` itself (the console script, or ``python -m
    cc_motiongen``), not another program (pytest, a user's script) that called its entry."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name == "cc_motiongen.__main__":
        return True
    return Path(getattr(main, "__file__", None) or "").name in SCRIPT_NAMES


def exit_status(code: object) -> int:
    """The process status ``sys.exit(code)`` gives: None is 0, an int itself, anything else is
    printed to stderr and is 1."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def leave(code: object = 0) -> None:
    """End the process with ``sys.exit(code)``'s status, without the interpreter's teardown."""
    status = exit_status(code)
    for thread in threading.enumerate():
        if thread is not threading.main_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: as CPython's own exit says
            status = FLUSH_FAILED
    os._exit(status)
