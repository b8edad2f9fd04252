"""Clocks: the wall clock for hardware, a deterministic one for simulation."""

from __future__ import annotations

import time


class WallClock:
    """Real time, for hardware runs."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt: float) -> None:
        if dt > 0:
            time.sleep(dt)


class SimClock:
    """Deterministic simulated time: ``sleep`` advances it instantly."""

    def __init__(self, t0: float = 0.0) -> None:
        self._t = float(t0)

    def now(self) -> float:
        return self._t

    def sleep(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"cannot sleep a negative time ({dt} s)")
        self._t += float(dt)
