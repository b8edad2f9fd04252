"""Clocks: the wall clock for hardware, a deterministic one for simulation."""

from __future__ import annotations

import time
from collections.abc import Callable


class WallClock:
    """Real time, for hardware runs."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt: float) -> None:
        if dt > 0:
            time.sleep(dt)


class SimClock:
    """Deterministic simulated time: ``sleep`` advances it instantly.

    Simulated devices register with :meth:`subscribe` so that the world they move (a held
    block, the arm's pose) is up to date whenever time has passed.
    """

    def __init__(self, t0: float = 0.0) -> None:
        self._t = float(t0)
        self._subscribers: list[Callable[[], None]] = []

    def subscribe(self, advance: Callable[[], None]) -> None:
        """Call ``advance()`` after every step of time."""
        self._subscribers.append(advance)

    def now(self) -> float:
        return self._t

    def sleep(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"cannot sleep a negative time ({dt} s)")
        self._t += float(dt)
        for advance in self._subscribers:
            advance()
