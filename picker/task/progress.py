"""How ``picker run`` shows its progress: a readable line per step a person follows, or the
transitions as JSON lines (``--log-json``).

The state machine logs every transition on the ``picker.task`` logger: the message is the
JSON line, and the record carries the same fields as ``record.transition`` (a dict: ``t``
[s since the run started, on the rig's clock], ``from``, ``event``, ``to``, ``reason``,
``block``, ``dt`` [s spent in the state just left]). :class:`ProgressFormatter` turns them
into lines such as::

    [   1.5 s] DETECT: 5 blocks found in survey view 2
    [   4.0 s] SELECT: fish-1 at (0.212, 0.051) m -> fish bin
    [   6.3 s] ALIGN fish-1: RMS 0.342 px in 2.1 s

and leaves out the plain ``ok`` steps between them (INIT -> HOME, LIFT -> TRANSPORT, ...).
"""

from __future__ import annotations

import logging
import sys
from typing import TextIO

#: States whose lines name the block being handled.
_BLOCK_STATES = frozenset(
    {"APPROACH", "ALIGN", "GRASP", "LIFT", "TRANSPORT", "PLACE", "RELEASE", "RETREAT"}
)


#: Events that are the normal way on: the line is the reason alone.
_ON = frozenset({"ok", "more survey poses", "all poses surveyed", "next block", "no block left"})


def describe(tr: dict) -> str | None:
    """The readable line for one transition (see the module docstring), or None for a step
    not worth a line."""
    src, event, why, block = tr["from"], tr["event"], tr.get("reason", ""), tr.get("block")
    head = f"[{tr['t']:7.1f} s] {src}"
    if block and src in _BLOCK_STATES:
        head += f" {block}"
        if why.startswith(f"{block} "):  # "fish-1 in fish bin" after "RELEASE fish-1"
            why = why[len(block) + 1 :]
    if event == "fault":
        return f"{head}: FAULT: {why}"
    if src == "ALIGN" and event == "ok":
        return f"{head}: {why} in {tr.get('dt', 0.0):.1f} s"
    if event in _ON:
        wanted = src in ("DETECT", "SELECT", "GRASP", "RELEASE")
        return f"{head}: {why}" if why and wanted else None
    return f"{head}: {event}" + (f": {why}" if why else "")


class ProgressFormatter(logging.Formatter):
    """Readable lines for the task's transitions (:func:`describe`); other records as
    their message."""

    def format(self, record: logging.LogRecord) -> str:
        tr = record.__dict__.get("transition")
        if tr is None:
            return record.getMessage()
        return describe(tr) or ""


class _SkipEmpty(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        tr = record.__dict__.get("transition")
        return tr is None or describe(tr) is not None


class _ProgressHandler(logging.StreamHandler):
    """The handler :func:`show_progress` adds (so that a second call replaces it)."""


def show_progress(json_lines: bool = False, stream: TextIO | None = None) -> logging.Handler:
    """Print the task's progress on ``stream`` (stderr): readable lines, or the JSON lines.

    Returns the handler (on the ``picker.task`` logger, which stops passing its records
    up), for :func:`logging.Logger.removeHandler`; it replaces one an earlier call added.
    """
    log = logging.getLogger("picker.task")
    for old in [h for h in log.handlers if isinstance(h, _ProgressHandler)]:
        log.removeHandler(old)
    handler = _ProgressHandler(stream if stream is not None else sys.stderr)
    if json_lines:
        handler.setFormatter(logging.Formatter("%(message)s"))
    else:
        handler.setFormatter(ProgressFormatter())
        handler.addFilter(_SkipEmpty())
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False
    return handler
