"""Faults injected into a running task at random moments, for ``picker bench soak``.

Each fault is what a real rig does to a sorting run, injected through the simulated
hardware's own fault drills (nothing in the task is patched):

- ``servo_alarm``: a servo's overload alarm mid-move (the servo drops torque or holds, as
  its shutdown register says).
- ``port_lost`` (HIL only): the USB adapter unplugged, plugged back a few seconds later.
- ``frozen_camera``: the camera stalls and repeats its last frame.
- ``knocked_block``: the held block is knocked out of the fingers while carried.
- ``fiducials_covered``: a hand over the table's fiducials for a few seconds while aligning.
- ``sigterm``: ``systemctl stop`` / ``docker stop``: SIGTERM to this process.

The rig's :class:`~picker.rigs.drills.FaultDrills` raise them through the simulated
hardware.

:class:`FaultInjector` is a task listener: it counts transitions and fires its fault once,
on the first entry to one of the fault's states after ``after`` transitions, then
:meth:`FaultInjector.clear` takes the fault away again (the alarm cleared by a reboot, the
camera replugged, the hand lifted) before the run is resumed.
"""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass

import numpy as np

from picker.errors import PickerError
from picker.interfaces import Frame, Rig
from picker.rigs.drills import Drillable

#: Every kind of fault; ``port_lost`` needs the HIL rig.
FAULT_KINDS = (
    "servo_alarm",
    "port_lost",
    "frozen_camera",
    "knocked_block",
    "fiducials_covered",
    "sigterm",
)

#: The states whose entry may fire each fault (None: any state but INIT and the terminals).
_FIRES_ON: dict[str, tuple[str, ...] | None] = {
    "servo_alarm": ("APPROACH", "LIFT", "TRANSPORT", "RETREAT", "HOME", "SURVEY"),
    "port_lost": ("APPROACH", "ALIGN", "TRANSPORT", "SURVEY"),
    "frozen_camera": ("ALIGN", "DETECT", "APPROACH"),
    "knocked_block": ("TRANSPORT",),  # lifted clear: it falls to the table, not back in
    "fiducials_covered": ("ALIGN",),
    "sigterm": None,
}
_NEVER = ("INIT", "DONE", "FAULT")


@dataclass(frozen=True)
class FaultPlan:
    """One fault: what, when and where.

    Attributes:
        kind: one of :data:`FAULT_KINDS`.
        after: transitions that must pass before it may fire.
        delay_s: for a servo alarm, how far into the move it strikes; for a lost port or
            covered fiducials, how long the fault lasts [s, rig clock].
        servo_id: the servo that raises the alarm.
    """

    kind: str
    after: int
    delay_s: float
    servo_id: int

    @staticmethod
    def draw(kind: str, rig: Rig, rng: np.random.Generator) -> FaultPlan:
        """A random moment and servo for ``kind`` (the first 3-60 transitions of a run)."""
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault {kind!r}; expected one of {FAULT_KINDS}")
        ids = [j.id for j in rig.servo_map.joints]
        delay = float(rng.uniform(0.05, 0.5)) if kind == "servo_alarm" else rng.uniform(1, 4)
        return FaultPlan(kind, int(rng.integers(3, 60)), float(delay), int(rng.choice(ids)))


class FaultInjector:
    """A task listener that fires one :class:`FaultPlan` on its rig (see the module doc).

    Attributes:
        fired_in: the state whose entry fired the fault ("" until it fires).
    """

    def __init__(self, rig: Rig, plan: FaultPlan) -> None:
        if not isinstance(rig, Drillable):
            raise PickerError("fault injection needs a simulated rig (--sim or --hil)")
        self.rig, self.plan, self.drills = rig, plan, rig.drills
        self.fired_in = ""
        self._seen = 0
        self._until: float | None = None  # when a lasting fault ends [s, rig clock]

    # -- TaskListener ---------------------------------------------------------------------

    def transition(self, t: float, src: str, event: str, dst: str, reason: str) -> None:
        self._seen += 1
        self._maybe_lift(t)
        states = _FIRES_ON[self.plan.kind]
        wanted = dst not in _NEVER if states is None else dst in states
        if not self.fired_in and self._seen >= self.plan.after and wanted:
            self.fired_in = dst
            self._fire()

    def frame(self, frame: Frame, rig: Rig) -> None:
        self._maybe_lift(frame.t)

    def detections(self, frame: Frame, detections: list) -> None:
        pass

    def alignment(self, block: str, result: object) -> None:
        pass

    # -- faults ---------------------------------------------------------------------------

    def _fire(self) -> None:
        d, p = self.drills, self.plan
        if p.kind == "servo_alarm":
            d.servo_alarm(p.servo_id, p.delay_s)
        elif p.kind == "port_lost":
            d.drop_port(p.delay_s)
        elif p.kind == "frozen_camera":
            d.freeze_camera()
        elif p.kind == "knocked_block":
            d.knock_block()
        elif p.kind == "fiducials_covered":
            d.cover_fiducials(True)
            self._until = self.rig.clock.now() + p.delay_s
        elif p.kind == "sigterm":
            os.kill(os.getpid(), signal.SIGTERM)

    def _maybe_lift(self, t: float) -> None:
        if self._until is not None and t >= self._until:
            self.drills.cover_fiducials(False)
            self._until = None

    def clear(self) -> None:
        """Take the fault away before the run is resumed (alarms cleared as a power cycle
        would, the port back, the camera replugged, the hand lifted)."""
        self._until = None
        self.drills.clear()
