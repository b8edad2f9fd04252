"""A training recipe of several stages run by one command, resumable between and within
stages: ``OUT/stages.json`` records the command, the stage in progress and each finished
stage's report.

Resumed, the finished stages are skipped (their reports reused), and the stage that was in
progress is told to resume (it continues from its own checkpoint when it wrote one, else it
starts again). Every stage begins from files on disk and its own seed, never from another
stage's memory, so an interrupted and resumed recipe ends with the same weights as one run
straight through.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from picker.detection.errors import ModelCardError
from picker.fileio import atomic_write_text

STATE = "stages.json"


@dataclass
class Stage:
    """One stage: ``run(resume)`` does the work and returns its report (JSON-able)."""

    name: str
    run: Callable[[bool], dict[str, Any]]


def read_state(out: Path) -> dict[str, Any]:
    """The recipe state of ``out``.

    Raises:
        ModelCardError: missing or not a recipe state.
    """
    path = out / STATE
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelCardError(path, "no recipe state to resume from") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelCardError(path, f"unreadable recipe state: {e}") from None
    if not isinstance(state, dict) or not isinstance(state.get("done"), dict):
        raise ModelCardError(path, "not a recipe state (no 'done' object)")
    return state


def run_stages(
    out: Path,
    stages: list[Stage],
    resume: bool,
    command: str,
    write: bool = True,
    barrier: Callable[[], None] = lambda: None,
) -> dict[str, Any]:
    """Run ``stages`` in order, skipping those a resumed run already finished.

    Args:
        out: the folder of ``stages.json``.
        stages: the recipe.
        resume: continue the recipe recorded in ``out``.
        command: this command line (the first is kept; resumes are listed).
        write: record the state (only one process of a distributed run writes).
        barrier: waits for every process (after each stage, and before it starts: the
            state is written before any process reads a stage's output).

    Returns:
        The state: ``command``, ``resumed_with``, ``done`` (stage name -> report; one
        without ``seconds`` gets the stage's wall time in this run), and ``stopped`` (a
        stage's name) when that stage reported it ended early (``report["stopped"]``,
        a time box): the later stages are not run, and a resumed run continues it.
    """
    if resume:
        state = read_state(out)
        state["resumed_with"] = [*state.get("resumed_with", []), command]
    else:
        state = {"command": command, "resumed_with": [], "done": {}, "current": None}
    for stage in stages:
        if stage.name in state["done"]:
            continue
        resume_stage = resume and state.get("current") == stage.name
        state["current"] = stage.name
        _write(out, state, write)
        barrier()
        t0 = time.perf_counter()
        report = stage.run(resume_stage)
        report.setdefault("seconds", round(time.perf_counter() - t0, 1))
        if report.get("stopped"):  # a time box ended it: left current, for --resume
            state["stopped"] = stage.name
            return state
        state["done"][stage.name] = report
        state["current"] = None
        _write(out, state, write)
        barrier()
    state.pop("stopped", None)
    return state


def _write(out: Path, state: dict[str, Any], write: bool) -> None:
    if write:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / STATE, json.dumps(state, indent=1) + "\n")
