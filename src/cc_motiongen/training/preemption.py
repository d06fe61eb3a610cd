"""Preemption: SIGTERM asks a training run to stop at its next optimizer step.

Spot and preemptible machines send SIGTERM before they go; the loop then saves a checkpoint
of the step it is in and exits (status 143 from the command), and ``--resume`` continues it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any


@dataclass
class StopRequest:
    """One process stops once a signal arrived; several ranks stop when one of them had a
    signal at the last sum over ranks (so that all stop at the same step)."""

    distributed: bool
    signal: int | None = None
    agreed: bool = False  # distributed: some rank had a signal at the last sum
    _previous: Any = field(default=None, repr=False)  # the handler to put back
    _installed: bool = field(default=False, repr=False)

    @property
    def now(self) -> bool:
        return self.agreed if self.distributed else self.signal is not None

    def install(self) -> None:
        """Take SIGTERM (only the main thread can take signals: elsewhere, never set)."""
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._on_sigterm)
            self._installed = True

    def release(self) -> None:
        """Give SIGTERM back: from here on it ends the process again (idempotent)."""
        if self._installed:
            signal.signal(signal.SIGTERM, self._previous)
            self._installed = False

    def _on_sigterm(self, signum: int, frame: Any) -> None:
        self.signal = signum


@contextmanager
def sigterm_stops(distributed: bool) -> Iterator[StopRequest]:
    """While inside (or until ``release``), SIGTERM sets the yielded request instead of ending
    the process."""
    stop = StopRequest(distributed=distributed)
    stop.install()
    try:
        yield stop
    finally:
        stop.release()
