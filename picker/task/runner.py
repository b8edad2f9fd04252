"""Running a state machine from its transition table, with every transition logged.

:class:`StateMachine` holds what is the same for any task: look up the next state in
:data:`~picker.task.states.TRANSITIONS`, turn library errors and Ctrl-C into FAULT, log a
JSON line per transition (logger ``picker.task``) and tell the listener. The task's
states are the subclass's handlers (:class:`~picker.task.machine.PickAndPlace`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from typing import Protocol

from picker.errors import PickerError
from picker.interfaces import Frame, Rig, SteppedClock
from picker.task.interrupts import Terminated
from picker.task.report import BlockReport, RunReport
from picker.task.states import TERMINAL, Event, State, next_state
from picker.visual_servo.align_result import AlignResult

log = logging.getLogger("picker.task")
E = Event


class BlockDetector(Protocol):
    """Finds and names blocks in a frame; ``classes`` are the names it can give (empty:
    any, as the simulator's truth)."""

    @property
    def classes(self) -> tuple[str, ...]: ...
    def detect(self, frame: Frame) -> list: ...


class TaskListener(Protocol):
    """What a recorder (rerun) is told; every method optional in spirit."""

    def transition(self, t: float, src: str, event: str, dst: str, reason: str) -> None: ...
    def frame(self, frame: Frame, rig: Rig) -> None: ...
    def detections(self, frame: Frame, detections: list) -> None: ...
    def alignment(self, block: str, result: AlignResult) -> None: ...


class StateMachine:
    """The loop of a table-driven machine; subclasses fill ``_handlers`` and the fields."""

    rig: Rig
    listener: TaskListener | None
    report: RunReport
    interrupted: bool
    terminated: bool = False  # the interrupt was SIGTERM
    _t_start: float = 0.0  # the rig's clock when the run began
    #: Called with the report whenever a block's outcome changes and when the run ends
    #: (:class:`picker.task.resume.ReportWriter` writes it to disk), or None.
    checkpoint: Callable[[RunReport], None] | None = None
    _picked: list[BlockReport]  # blocks in the order SELECT took them (again after a retry)
    _picked_before: tuple[BlockReport, ...] = ()  # picked by the run this one resumes
    _handlers: dict[State, Callable[[], Event]]
    _current: BlockReport | None
    _state: State
    _why: str
    _fault_reason: str

    # -- running ------------------------------------------------------------------------------

    def run(self) -> RunReport:
        """Run from INIT to DONE or FAULT; returns the report (also on a fault).

        Ctrl-C or SIGTERM (:class:`~picker.task.interrupts.Terminated`) anywhere (in a
        state's work or between states) goes to FAULT: the arm is stopped and
        :attr:`interrupted` is set (and :attr:`terminated` for SIGTERM).
        """
        state = State.INIT
        self._picked = list(self._picked_before)
        self._t_start = self.rig.clock.now()
        self.report.time_base = "simulated" if isinstance(self.rig.clock, SteppedClock) else "wall"
        self._written: object = None
        while True:
            try:
                dst = self._step(state)
                if dst is not None:
                    self._save(dst, changed_only=True)
            except KeyboardInterrupt as e:
                self._interrupt(e)
                dst = State.FAULT if state is not State.FAULT else None
            if dst is None:
                break
            state = dst
        self._in_pick_order()
        self._save(state, changed_only=False)
        return self.report

    def _save(self, state: State, changed_only: bool) -> None:
        """Bring the report up to date; hand it to :attr:`checkpoint` when a block's
        outcome (or the set of blocks) changed since the last time, or at the end."""
        self.report.state = state.value
        self.report.sim_s = self.rig.clock.now() - self._t_start
        if self.checkpoint is None:
            return
        outcomes = [(id(b), b.outcome) for b in self.report.blocks]
        if changed_only and outcomes == self._written:
            return
        self.checkpoint(self.report)
        self._written = outcomes

    def _in_pick_order(self) -> None:
        """The report's blocks in the order they were picked, then the others as found."""
        first = {id(b): i for i, b in reversed(list(enumerate(self._picked)))}
        n = len(first)
        blocks = list(enumerate(self.report.blocks))
        blocks.sort(key=lambda ib: (first.get(id(ib[1]), n), ib[0]))
        self.report.blocks[:] = [b for _, b in blocks]

    def _step(self, state: State) -> State | None:
        """Run one state; the next state, or None when the run has ended."""
        t0 = self.rig.clock.now()
        self._why = ""
        self._state = state
        try:
            event = self._handlers[state]()
        except KeyboardInterrupt as e:
            if state is State.FAULT:
                raise
            self._interrupt(e)
            event = E.FAULT
        except PickerError as e:  # ArmError, StaleCameraError, UnsafeCommandError, ...
            event, self._fault_reason = E.FAULT, f"{state.value}: {e}"
        if self._current is not None:
            self._current.phase_s[state.value] += self.rig.clock.now() - t0
        if state is State.DONE and event is E.FAULT:
            dst = State.FAULT  # going home failed: stop there
        elif state in TERMINAL:
            return None
        else:
            dst = next_state(state, event)
        why = self._fault_reason if event is E.FAULT else self._why
        self._log(state, event, dst, why, self.rig.clock.now() - t0)
        return dst

    def _interrupt(self, e: KeyboardInterrupt) -> None:
        self.interrupted = True
        self.terminated = isinstance(e, Terminated)
        how = "terminated (SIGTERM)" if self.terminated else "interrupted (Ctrl-C)"
        self._fault_reason = f"{how}: arm stopped"

    def _log(self, src: State, event: Event, dst: State, reason: str, dt: float) -> None:
        """One transition: a JSON line on the ``picker.task`` logger (the same fields in
        ``record.transition``, see :mod:`picker.task.progress`), and the listener told.

        ``t`` counts from the run's start (the listener gets the rig's clock, as frames do).
        """
        t = self.rig.clock.now()
        self.report.transitions += 1
        block = self._current.name if self._current else None
        if src is State.SELECT and event is E.NEXT and self._current is not None:
            self._picked.append(self._current)
        tr = {"t": round(t - self._t_start, 3), "from": src.value, "event": event.value,
              "to": dst.value, "reason": reason, "block": block, "dt": round(dt, 3)}  # fmt: skip
        log.info(json.dumps(tr), extra={"transition": tr})
        if self.listener is not None:
            self.listener.transition(t, src.value, event.value, dst.value, reason)
