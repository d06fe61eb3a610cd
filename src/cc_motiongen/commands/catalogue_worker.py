"""Each song of a catalogue generated in a child process, so that no song can end the catalogue.

A song's work runs native code (libsndfile, librosa's kernels, BLAS, the accelerator's driver)
where a fault is a signal, not an exception: in the catalogue's own process, one bad song would
end every song after it. :class:`SongWorker` keeps one child (``multiprocessing``'s ``spawn``:
a fresh interpreter, safe with threads and CUDA) that loads the model once and generates the
songs it is sent one at a time, answering each with its outcome. When the child dies (a signal,
``os._exit``, the out-of-memory killer), the song it was working on is ``failed`` with how it
died, its staging folder is removed, and a fresh child takes the next song.

The child's temporary files (a ``gs://`` song's download, a bucket's staging folder) go under a
scratch folder of the parent's (``tempfile.tempdir`` in the child), removed whenever a child
ends, so a crash leaves none. ``faulthandler`` is on in the child: a fatal signal writes the
Python stack of the song's work to stderr before the child dies.
"""

from __future__ import annotations

import faulthandler
import logging
import multiprocessing
import shutil
import signal
import tempfile
from collections.abc import Callable
from contextlib import suppress
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import TYPE_CHECKING

from cc_motiongen.commands.catalogue_store import Destination
from cc_motiongen.errors import CCMGError

if TYPE_CHECKING:
    from cc_motiongen.checkpoint.exported import LoadedModel
    from cc_motiongen.config import Settings
    from cc_motiongen.inference.generation import GenerateOptions

log = logging.getLogger(__name__)

# One song's work in the child: (song, stem, destination, settings, the generation's options,
# the child's loaded model) -> the verdict message.
SongWork = Callable[[str, str, Destination, "Settings", "GenerateOptions", "LoadedModel"], str]


@dataclass(frozen=True)
class Job:
    """What the parent sends the child for one song."""

    song: str
    stem: str
    out: str  # the catalogue's OUT, as given


@dataclass(frozen=True)
class Answer:
    """What the child sends back: ``ok`` with the verdict, or ``failed`` with the error."""

    status: str
    message: str


@dataclass(frozen=True)
class ChildSetup:
    """Everything the child needs, sent once at its start (pickled by ``spawn``)."""

    settings: Settings
    device: str
    options: GenerateOptions
    work: SongWork
    scratch: str


def serve(conn: Connection, setup: ChildSetup) -> None:
    """The child: load the model on the first song, then answer each job until ``None``."""
    from cc_motiongen.inference.generation import load_generation_model

    faulthandler.enable()
    tempfile.tempdir = setup.scratch
    loaded = None
    while (job := conn.recv()) is not None:
        try:
            if loaded is None:
                loaded = load_generation_model(setup.options.model, setup.device)
            verdict = setup.work(
                job.song, job.stem, Destination(job.out), setup.settings, setup.options, loaded
            )
            answer = Answer("ok", verdict)
        except CCMGError as exc:  # a bad file: its error says what is wrong with it
            answer = Answer("failed", str(exc))
        except Exception as exc:  # anything else fails this song only; the traceback is logged
            log.warning("song %s failed", job.song, exc_info=True)
            answer = Answer("failed", f"{type(exc).__name__}: {exc}")
        conn.send(answer)


def death_message(exitcode: int | None) -> str:
    """How the child ended, for the summary: a signal by name, or an exit status."""
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return (
            f"the song's worker process was killed by {name} (exit {exitcode}) while "
            "generating it; its stack, if any, is in the log above"
        )
    return f"the song's worker process exited with status {exitcode} before finishing it"


@dataclass
class SongWorker:
    """The parent's side: one live child at a time, started when a song needs it."""

    settings: Settings
    device: str
    options: GenerateOptions
    work: SongWork
    starts: int = 0  # children started (the model is loaded once per child)
    _process: BaseProcess | None = field(default=None, repr=False)
    _conn: Connection | None = field(default=None, repr=False)
    _scratch: Path | None = field(default=None, repr=False)

    def __enter__(self) -> SongWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _start(self) -> tuple[BaseProcess, Connection]:
        context = multiprocessing.get_context("spawn")
        self._scratch = Path(tempfile.mkdtemp(prefix="ccmg-song-worker-"))
        setup = ChildSetup(self.settings, self.device, self.options, self.work, str(self._scratch))
        parent, child = context.Pipe()
        process = context.Process(
            target=serve, args=(child, setup), daemon=True, name="ccmg-song-worker"
        )
        process.start()
        child.close()
        self._process, self._conn = process, parent
        self.starts += 1
        return process, parent

    def generate(self, song: str, stem: str, destination: Destination) -> Answer:
        """``song`` generated by the child into ``destination``; a dead child: ``failed``."""
        process, conn = (
            (self._process, self._conn)
            if self._process is not None and self._conn is not None and self._process.is_alive()
            else self._start()
        )
        try:
            conn.send(Job(song, stem, destination.root))
            wait([conn, process.sentinel])
            if conn.poll():
                answer = conn.recv()
                assert isinstance(answer, Answer)
                return answer
        except (EOFError, BrokenPipeError, ConnectionResetError):
            pass  # the child is gone: how it ended is its exit code
        process.join()
        message = death_message(process.exitcode)
        self._discard()
        destination.discard_staging(stem)
        return Answer("failed", message)

    def _discard(self) -> None:
        """Forget the child (ended) and remove its scratch folder."""
        if self._conn is not None:
            self._conn.close()
        if self._scratch is not None:
            shutil.rmtree(self._scratch, ignore_errors=True)
        self._process = self._conn = self._scratch = None

    def close(self) -> None:
        """Ask the child to stop, wait for it, and clean up."""
        if self._process is not None and self._conn is not None:
            with suppress(BrokenPipeError, ConnectionResetError):  # gone already: joined below
                self._conn.send(None)
            self._process.join(timeout=60)
            if self._process.is_alive():
                self._process.kill()
                self._process.join()
        self._discard()
