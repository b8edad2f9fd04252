"""SIGTERM handled as Ctrl-C is: the arm stops safely, the report and recording are written.

``systemctl stop``, ``docker stop`` and ``timeout`` send SIGTERM, whose default action ends
the process at once (the arm left moving, the recording without its footer). Inside
:func:`sigterm_raises` it raises :class:`Terminated` instead, a ``KeyboardInterrupt``, so
every place that stops the arm on Ctrl-C (the state machine's FAULT, the driver's
interrupted-transaction recovery) does the same for SIGTERM. Exit code 143 (128 + 15).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: Exit code of a run ended by SIGTERM (the shell's 128 + signal number).
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (raised in the main thread by :func:`sigterm_raises`)."""


class SigtermGuard:
    """While armed, the first SIGTERM raises :class:`Terminated`; later ones are noted
    and ignored (so that a second signal cannot break off the stop the first began)."""

    def __init__(self) -> None:
        self.armed = True
        self.received = 0

    def handler(self, signum: int, frame: object) -> None:
        self.received += 1
        if self.armed and self.received == 1:
            raise Terminated(f"signal {signum}")

    def disarm(self) -> None:
        """From here on a SIGTERM is only counted (the report is being written)."""
        self.armed = False


@contextmanager
def sigterm_raises() -> Iterator[SigtermGuard]:
    """Turn SIGTERM into :class:`Terminated` in this block (main thread only; elsewhere
    the block runs with SIGTERM's handling unchanged)."""
    guard = SigtermGuard()
    if threading.current_thread() is not threading.main_thread():
        yield guard
        return
    old = signal.signal(signal.SIGTERM, guard.handler)
    try:
        yield guard
    finally:
        signal.signal(signal.SIGTERM, old)
