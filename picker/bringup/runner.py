"""The bring-up sequence: its steps in order, which of them to run, and running them.

A new folder runs every step. A folder that holds a bring-up (``bringup.json``) is refused
unless the request says what to do with it: ``resume`` runs from the first step that has
not passed (an interrupted one is marked ``running``: it runs again), ``redo=STEP`` runs
that step alone, ``start=STEP`` runs it and every step after it. A step run again drops
the results of every later step (they were made from its files: a mount solved with the
old servo map is stale), so ``redo`` is followed by ``resume``. The run stops at the first
step that fails (the later ones build on it). Before and after every step the state file
is rewritten and the rig file names what is calibrated so far.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from picker.bringup.folder import Setup, write_rig_file
from picker.bringup.state import STATE_FILE, BringupError, BringupState, StepResult, load_state
from picker.config import did_you_mean
from picker.errors import ConfigError, PickerError

__all__ = ["STEPS", "StepFn", "check_request", "open_state", "run_steps", "steps_to_run"]

#: The steps, in the order they run.
STEPS = ("port-and-bus", "joints", "intrinsics", "hand-eye", "verify")

StepFn = Callable[[Setup], StepResult]


def _step_name(name: str, flag: str) -> str:
    if name not in STEPS:
        raise BringupError(f"{flag} {name!r}: no such step{did_you_mean(name, list(STEPS))}; "
                           f"steps: {', '.join(STEPS)}")  # fmt: skip
    return name


def check_request(resume: bool, redo: str | None, start: str | None) -> None:
    """At most one of ``resume``, ``redo``, ``start``, each naming a known step.

    Raises:
        BringupError: two given, or an unknown step (with a suggestion).
    """
    given = [f for f, v in (("--resume", resume), ("--redo", redo), ("--from", start)) if v]
    if len(given) > 1:
        raise BringupError(f"{' and '.join(given)}: give one of them")
    if redo:
        _step_name(redo, "--redo")
    if start:
        _step_name(start, "--from")


def open_state(
    folder: Path, resume: bool, redo: str | None, start: str | None
) -> BringupState | None:
    """The folder's state (None: a new bring-up), checked against the request.

    Raises:
        BringupError: a folder with a bring-up and no request what to do with it, a request
            for a folder without one, or a folder that is a file.
        ConfigError: a bad state file (naming it and the key).
    """
    check_request(resume, redo, start)
    if folder.exists() and not folder.is_dir():
        raise BringupError(f"--out {folder}: is a file, not a rig folder")
    path = folder / STATE_FILE
    if not path.exists():
        if resume or redo or start:
            flag = "--resume" if resume else "--redo" if redo else "--from"
            raise BringupError(f"{flag}: {folder} holds no bring-up ({STATE_FILE}); start one "
                               "without it")  # fmt: skip
        if (folder / "rig.toml").exists():  # a rig made by hand: never overwritten
            raise BringupError(f"--out {folder}: holds a rig.toml that no bring-up wrote; "
                               "choose a new folder")  # fmt: skip
        return None
    state = load_state(path, STEPS)
    if not (resume or redo or start):
        done = [s for s in STEPS if state.passed(s)]
        raise BringupError(
            f"{folder} already holds a bring-up (passed: {', '.join(done) or 'none'}): "
            "--resume to go on, --redo STEP or --from STEP to run steps again"
        )
    return state


def steps_to_run(
    state: BringupState, resume: bool, redo: str | None, start: str | None
) -> list[str]:
    """The steps this request runs, in order (module docstring)."""
    if redo:
        return [redo]
    if start:
        return list(STEPS[STEPS.index(start) :])
    if resume:
        todo = [s for s in STEPS if not state.passed(s)]
        return list(STEPS[STEPS.index(todo[0]) :]) if todo else []
    return list(STEPS)


def run_steps(
    setup: Setup,
    state: BringupState,
    names: list[str],
    steps: dict[str, StepFn],
) -> bool:
    """Run ``names`` in order, saving the state around each; stop at the first failure.

    Returns:
        True when every step run passed.
    """
    # a step run again invalidates every later one (its files were made from this one's)
    first = STEPS.index(names[0]) if names else len(STEPS)
    for later in STEPS[first:]:
        state.steps.pop(later, None)
    if names:
        write_rig_file(setup, [s for s in STEPS if state.passed(s)])
    for name in names:
        before = [s for s in STEPS if state.passed(s)]
        missing = [s for s in STEPS[: STEPS.index(name)] if s not in before]
        if missing:
            raise BringupError(
                f"step {name} needs {', '.join(missing)} passed first: --from {missing[0]}"
            )
        setup.say(f"[{STEPS.index(name) + 1}/{len(STEPS)}] {name} ...")
        state.steps[name] = StepResult("running")
        state.save()
        t0 = time.monotonic()
        try:
            result = steps[name](setup)
        except ConfigError:
            raise  # a bad file: named by the message, nothing to record
        except PickerError as e:  # the step's own refusal: a failure with its message
            result = StepResult("fail", "stopped", str(e))
        result.data.setdefault("wall_s", round(time.monotonic() - t0, 2))
        state.steps[name] = result
        state.save()
        write_rig_file(setup, [s for s in STEPS if state.passed(s)])
        mark = "PASS" if result.passed else "FAIL"
        setup.say(f"    {mark} {name}: {result.figure}")
        if not result.passed:
            setup.say(f"    advice: {result.advice}")
            return False
    return True
