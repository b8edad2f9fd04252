"""Faults of the simulated arm: injected servo alarms and a block slipping from the fingers
(and the fingers moved by hand, torque off, for a scripted bring-up).

A mixin of :class:`picker.sim.arm.SimArm` (its state lives there); split out so that the arm
module holds the motion and grasping alone.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from picker.dynamixel.servo_map import ServoMap
from picker.errors import ArmNotEnabledError, PickerError, ServoAlarm
from picker.sim.world import Block

if TYPE_CHECKING:
    from picker.sim.grasp import Grasp


class SimArmFaults:
    """Alarm injection and slips for :class:`picker.sim.arm.SimArm`."""

    servo_map: ServoMap
    _alarms: dict[int, tuple[str, ...]]
    _fault: PickerError | None
    _fault_raised: bool
    _enabled: bool
    _grasp: Grasp | None
    _opening: float
    _opening_goal: float

    def _advance(self) -> None:
        raise NotImplementedError

    def stop(self) -> list[PickerError]:
        raise NotImplementedError

    @property
    def faulted(self) -> PickerError | None:
        """The fault that stopped the arm (until :meth:`enable` succeeds again), or None."""
        return self._fault

    def inject_alarm(self, servo_id: int, name: str = "overload") -> None:
        """Make servo ``servo_id`` raise a hardware alarm now (tests, fault drills)."""
        if servo_id not in {s.id for s in self.servo_map.servos}:
            raise ValueError(f"no servo with ID {servo_id} in {self.servo_map.path}")
        self._advance()
        self._alarms[servo_id] = (*self._alarms.get(servo_id, ()), name)
        names = {s.id: s.name for s in self.servo_map.servos}
        self._fault = ServoAlarm(self._alarms, names)
        self._fault_raised = False
        self.stop()

    def slip(self) -> Block | None:
        """The held block slips out of the fingers and falls (fault drills); returns it."""
        self._advance()
        if self._grasp is None or self._grasp.held is None:
            return None
        block = self._grasp.held
        self._grasp.release()
        return block

    def guide_gripper(self, opening: float) -> None:
        """Hand-guiding with torque off (a bring-up's scripted person): the fingers are put
        at true ``opening`` [m], clamped to their travel."""
        self._advance()
        self._opening = self._opening_goal = min(
            max(opening, 0.0), self.servo_map.gripper.max_opening
        )

    def clear_alarms(self) -> None:
        """The alarms are gone (a reboot); ``enable()`` then clears the fault."""
        self._alarms.clear()

    def _raise_new_fault(self) -> None:
        if self._fault is not None and not self._fault_raised:
            self._fault_raised = True
            raise self._fault

    def _check_can_move(self, what: str) -> None:
        if self._fault is not None:
            self._fault_raised = True
            raise self._fault
        if not self._enabled:
            raise ArmNotEnabledError(f"arm torque is off: call enable() before {what}")
