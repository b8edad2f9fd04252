"""A small progress bar on stderr (no dependency): done/total, rate, ETA and free text."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Redraws one line at most every ``interval`` seconds; a new line when not a TTY.

    Example:
        >>> bar = Progress(3000, "render", unit="img")
        >>> bar.update(10, "loss 0.41")
        >>> bar.close()
    """

    def __init__(
        self,
        total: int,
        label: str,
        unit: str = "it",
        stream: TextIO | None = None,
        interval: float = 0.5,
        start: int = 0,
    ) -> None:
        self.total = total
        self.label = label
        self.unit = unit
        self.stream = stream or sys.stderr
        self.interval = interval
        self.done = start
        self._start_done = start
        self._t0 = time.perf_counter()
        self._last = 0.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        if not self._tty:
            self.interval = max(interval, 10.0)

    @property
    def rate(self) -> float:
        """Units per second since the bar started."""
        dt = time.perf_counter() - self._t0
        return (self.done - self._start_done) / dt if dt > 0 else 0.0

    def update(self, n: int = 1, text: str = "", force: bool = False) -> None:
        """Count ``n`` more units and redraw if due."""
        self.done += n
        now = time.perf_counter()
        if force or now - self._last >= self.interval:
            self._last = now
            self._draw(text)

    def _draw(self, text: str) -> None:
        rate = self.rate
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        frac = self.done / self.total if self.total else 1.0
        filled = int(24 * frac)
        eta = "?" if left == float("inf") else _hms(left)
        line = (
            f"{self.label} [{'#' * filled}{'.' * (24 - filled)}] {self.done}/{self.total} "
            f"{rate:.1f} {self.unit}/s ETA {eta} {text}"
        )
        if self._tty:
            self.stream.write("\r" + line + "\033[K")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self, text: str = "") -> None:
        """Draw the final state and end the line."""
        self._draw(text)
        if self._tty:
            self.stream.write("\n")
        self.stream.flush()


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
