"""What a command pays before and after its work, in real subprocesses: the modules imported
by ``generate --help`` and by the generate path, and the console entry's end of the process
(cc_motiongen/quick_exit.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

HEAVY = ("torch", "matplotlib", "scipy", "PIL", "soundfile", "imageio_ffmpeg")
GENERATE_PATH = (
    "cc_motiongen.inference.generation",
    "cc_motiongen.inference.song",
    "cc_motiongen.data.features",
    "cc_motiongen.commands.generation",
    "cc_motiongen.commands.report",
    "cc_motiongen.render.decode",
    "cc_motiongen.render.bvh_out",
    "cc_motiongen.render.video",
)
# imported where they are used, not by the generate path's modules: only a resampled song
# (scipy.signal), a refined phrase (scipy.optimize), a resampled motion (scipy.interpolate)
ON_USE = ("scipy.signal", "scipy.optimize", "scipy.interpolate")
DUMP_AT_EXIT = (
    "import atexit, json, sys\natexit.register(lambda: print(json.dumps(sorted(sys.modules))))\n"
)


def _python(code: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def _modules_after(code: str) -> set[str]:
    """The modules loaded when ``code`` is done: printed at exit (the console entry ends the
    process itself, running the ``atexit`` handlers)."""
    done = _python(DUMP_AT_EXIT + textwrap.dedent(code))
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


def test_generate_help_imports_none_of_the_heavy_libraries() -> None:
    loaded = _modules_after(
        """
        import runpy, sys
        sys.argv = ["cc-motiongen", "generate", "--help"]
        runpy.run_module("cc_motiongen", run_name="__main__")
        """
    )
    assert "cc_motiongen.cli" in loaded  # the command ran
    heavy = sorted(m for m in loaded if m.split(".")[0] in HEAVY)
    assert heavy == []


def test_the_generate_path_imports_scipy_parts_only_where_used() -> None:
    loaded = _modules_after("\n".join(f"import {module}" for module in GENERATE_PATH))
    assert "torch" in loaded and "scipy.ndimage" in loaded  # the path itself was imported
    assert sorted(m for m in ON_USE if m in loaded) == []


def test_leave_joins_threads_runs_atexit_and_flushes(tmp_path: Path) -> None:
    marks = tmp_path / "marks"
    done = _python(
        f"""
        import atexit, sys, threading, time
        from pathlib import Path
        from cc_motiongen.quick_exit import leave

        marks = Path({str(marks)!r})
        def late() -> None:
            time.sleep(0.3)
            with marks.open("a") as f:
                f.write("thread\\n")
        def at_exit() -> None:
            with marks.open("a") as f:
                f.write("atexit\\n")
        threading.Thread(target=late).start()
        atexit.register(at_exit)
        sys.stdout.write("unflushed output")  # no newline: still in the buffer
        sys.stderr.write("on stderr")
        leave(3)
        print("never")
        """
    )
    assert done.returncode == 3
    assert done.stdout == "unflushed output" and done.stderr == "on stderr"
    assert marks.read_text().splitlines() == ["thread", "atexit"]  # the thread ended first


def test_leave_gives_sys_exits_statuses() -> None:
    for code, status in ((None, 0), (0, 0), (2, 2), ("a message", 1)):
        done = _python(f"from cc_motiongen.quick_exit import leave\nleave({code!r})\n")
        assert done.returncode == status, (code, done.stderr)
        assert done.stderr == ("a message\n" if code == "a message" else "")


def test_the_console_entry_ends_through_leave_with_full_output() -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CCMG_")}
    command = [sys.executable, "-m", "cc_motiongen", "config", "show"]
    shown = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.endswith("\n") and "musicality:" in shown.stdout  # all of it, flushed
    bad = subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=300,
        env={**env, "CCMG_DIFFUSION__TIMESTEP": "5"},
    )
    assert bad.returncode == 2 and bad.stderr.startswith("error: ")


def test_the_command_ends_through_leave_and_a_caller_gets_system_exit() -> None:
    """As the command (``python -m cc_motiongen``: ``__main__`` is cc_motiongen's) the process
    ends in the entry, after the ``atexit`` handlers; called from another program the entry
    raises ``SystemExit`` with the status, and that program goes on."""
    as_the_command = _python(
        """
        import atexit, runpy, sys
        atexit.register(lambda: print("atexit ran"))
        sys.argv = ["cc-motiongen", "--version"]
        runpy.run_module("cc_motiongen", run_name="__main__", alter_sys=True)
        print("the caller went on")
        """
    )
    assert as_the_command.returncode == 0, as_the_command.stderr
    assert as_the_command.stdout.splitlines()[-1] == "atexit ran"
    assert "the caller went on" not in as_the_command.stdout
    called = _python(
        """
        import sys
        from cc_motiongen.cli import main
        sys.argv = ["cc-motiongen", "config", "show", "--config", "/nonexistent.yaml"]
        try:
            main()
        except SystemExit as exc:
            print("SystemExit", exc.code)
        """
    )
    assert called.returncode == 0, called.stderr
    assert called.stdout.splitlines()[-1] == "SystemExit 2"
    assert called.stderr.startswith("error: ")
