"""A catalogue song's work as the tests run it in the worker's child (``run_catalogue(work=...)``):
the real work, recording in a file which child loaded which model, and killing the child with a
real signal or exit for the songs the test names. Module-level functions: ``spawn`` sends them
by name, and the child imports this module from the parent's ``sys.path``.

The test names the record file and the songs to kill in environment variables that only this
module reads (the child inherits the parent's environment)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

from cc_motiongen.checkpoint.exported import LoadedModel
from cc_motiongen.commands import catalogue
from cc_motiongen.commands.catalogue_store import Destination
from cc_motiongen.config import Settings
from cc_motiongen.inference.generation import GenerateOptions

RECORD_ENV = "SONG_WORK_RECORD"  # file: one line "pid model-id device stem" per song
SEGFAULT_ENV = "SONG_WORK_SEGFAULT"  # stems whose child dies of SIGSEGV once staged
EXIT_ENV = "SONG_WORK_EXIT"  # stems whose child calls os._exit(3) before any work


def _stems(name: str) -> set[str]:
    return {s for s in os.environ.get(name, "").split(",") if s}


def recorded_work(
    song: str,
    stem: str,
    destination: Destination,
    settings: Settings,
    options: GenerateOptions,
    loaded: LoadedModel,
) -> str:
    """The catalogue's own work (``generate_song_folder``), recorded and maybe killed."""
    record = os.environ.get(RECORD_ENV)
    if record:
        device = next(loaded.denoiser.parameters()).device
        with Path(record).open("a") as f:
            f.write(f"{os.getpid()} {id(loaded)} {device} {stem}\n")
    if stem in _stems(EXIT_ENV):
        os._exit(3)
    if stem in _stems(SEGFAULT_ENV):
        # the whole song generated and staged in OUT/.tmp-<stem>, then a fault before the seal
        def fault(*args: object) -> None:
            os.kill(os.getpid(), signal.SIGSEGV)

        catalogue.seal = fault  # type: ignore[assignment]  # this child only
    return catalogue.generate_song_folder(song, stem, destination, settings, options, loaded)
