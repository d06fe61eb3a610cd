"""Preemption: SIGTERM asks a training run to stop at its next optimizer step (paper 10.4).

Spot and preemptible machines send SIGTERM before they go; the loop then saves a checkpoint
of the step it is in and exits (status 143 from the command), and ``--resume`` continues it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any


@dataclass
class StopRequest:
    """One process stops once a signal arrived; several ranks stop when one of them had a
    signal at the last sum over ranks (so that all stop at the same step)."""

    distributed: bool
    signal: int | None = None
    agreed: bool = False  # distributed: some rank had a signal at the last sum

    @property
    def now(self) -> bool:
        return self.agreed if self.distributed else self.signal is not None


@contextmanager
def sigterm_stops(distributed: bool) -> Iterator[StopRequest]:
    """While inside, SIGTERM sets the yielded request instead of ending the process (only the
    main thread can take signals: elsewhere the request is never set)."""
    stop = StopRequest(distributed=distributed)
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def on_sigterm(signum: int, frame: Any) -> None:
        stop.signal = signum

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGTERM, previous)
