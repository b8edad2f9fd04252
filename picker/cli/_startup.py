"""Ctrl-C while the command is still starting: a clean exit 130, not a traceback.

Python's own SIGINT handler raises ``KeyboardInterrupt`` wherever the signal lands; in the
first second (importing the command modules, building the parser) that is a traceback
through importlib. Until the command itself runs, SIGINT prints the same line ``main``
prints later and exits 130; :func:`command_starts` then hands SIGINT back to Python's
handler, whose ``KeyboardInterrupt`` the commands clean up after and ``main`` turns into 130.
A SIGINT that is ignored (a background job) stays ignored.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from types import FrameType


def _exit_130(signum: int, frame: FrameType | None) -> None:
    print("picker: interrupted", file=sys.stderr)
    raise SystemExit(130)  # no traceback, wherever in the imports it lands


def guard_startup() -> None:
    """From now until :func:`command_starts`, Ctrl-C exits 130 quietly."""
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _exit_130)
    except ValueError:  # not the main thread (an embedding program): leave SIGINT alone
        pass


def command_starts() -> None:
    """Give SIGINT back to Python's handler (``KeyboardInterrupt``) for the command."""
    try:
        if signal.getsignal(signal.SIGINT) is _exit_130:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:
        pass


def _is_the_command() -> bool:
    """This process is ``picker`` (the console script or ``python -m picker``), not a
    program that imports the package (a test runner keeps its own Ctrl-C)."""
    argv0 = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path()
    return argv0.name in ("picker", "picker.exe") or argv0.parts[-2:] == ("picker", "__main__.py")


if _is_the_command():
    guard_startup()  # on import: ``picker.cli`` imports this module before the command modules
