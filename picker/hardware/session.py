"""One arm's session on its bus: open, safe start, stop as ``on_stop`` says, close.

:class:`ArmSession` is the part of :class:`picker.hardware.arm.DynamixelArm` that the
control cycles stand on: the bus for the servo map's servos, opening it (ping and model
check of every servo, return delay 0), the safe start (present position written as goal,
read back, motion profile, only then torque on), the stop (hold or torque off, best
effort), and the group read-back of every servo that decodes alarms by name and stops the
arm on one.
"""

from __future__ import annotations

from typing import Self

import numpy as np

from picker.clock import WallClock
from picker.dynamixel.servo_map import ServoMap
from picker.errors import PickerError, ServoAlarm
from picker.hardware.bus import BusStats, DynamixelBus
from picker.hardware.ports import SDK_LATENCY_MS
from picker.hardware.readback import (
    STATUS_REGISTERS,
    Readback,
    ServoLayout,
    decode_readback,
)
from picker.hardware.setup import (
    bus_settings,
    check_goals,
    check_servos,
    set_return_delay_zero,
    torque_off_all,
    write_each,
    write_motion_profile,
)
from picker.interfaces import Clock


class ArmSession:
    """The servos of one servo map on one bus: open, enable, stop, close, read back
    (the arguments are :class:`picker.hardware.arm.DynamixelArm`'s)."""

    def __init__(
        self,
        servo_map: ServoMap,
        *,
        port: str | None = None,
        retries: int = 3,
        latency_ms: float = SDK_LATENCY_MS,
        clock: Clock | None = None,
        return_delay_zero: bool = True,
        limit_velocity: bool = True,
        max_step_dt: float | None = None,
    ) -> None:
        self.servo_map = servo_map
        self.joint_names = servo_map.joint_names
        self.clock: Clock = clock or WallClock()
        self.return_delay_zero = return_delay_zero
        self.limit_velocity = limit_velocity
        self.max_step_dt = None if max_step_dt is None else float(max_step_dt)
        #: Things the safe start chose not to do, for the user to read (e.g. EEPROM locked).
        self.notes: list[str] = []

        servos = servo_map.servos
        self._servos: dict[int, ServoLayout] = {s.id: ServoLayout.of(s) for s in servos}
        self._status_servos = {s.id: ServoLayout.of(s, STATUS_REGISTERS) for s in servos}
        self.protocol, baud, self._goal_reg = bus_settings(servo_map, self._servos)
        self._names = {s.id: s.name for s in servos}
        self._joints = servo_map.joints
        self._lower = servo_map.lower
        self._upper = servo_map.upper
        self._vmax = np.array([j.max_velocity for j in self._joints])
        self.bus = DynamixelBus(
            port or servo_map.port,
            baud,
            self.protocol,
            retries=retries,
            latency_ms=latency_ms,
            names=self._names,
        )
        self._torque = False  # what the servos were last told
        self._armed = False  # enable() completed: the command state below is valid
        self._fault: PickerError | None = None
        self._q_cmd = np.zeros(len(self._joints))
        self._t_cmd = 0.0
        self._gripper_ticks = servo_map.gripper.closed_ticks
        self._last = Readback()

    # -- context manager ---------------------------------------------------------------------

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        try:
            self.close()
        except PickerError as e:
            if exc is None:
                raise
            # Do not hide the error that got us here; attach the stop's failure to it.
            exc.add_note(f"while stopping the arm: {e}")

    # -- safe start --------------------------------------------------------------------------

    @property
    def stats(self) -> BusStats:
        return self.bus.stats

    @property
    def torque_enabled(self) -> bool:
        return self._torque

    @property
    def faulted(self) -> PickerError | None:
        """The fault that stopped the arm (until :meth:`enable` succeeds again), or None."""
        return self._fault

    def open(self) -> Self:
        """Open the port, ping every servo and check its model; nothing moves.

        Raises:
            PortNotFoundError: the port does not exist (lists the ones that do).
            ServoSetupError: every missing or wrong-model servo, by ID.
        """
        if self.bus.is_open:
            return self
        self.bus.open()
        try:
            check_servos(self.bus, self._servos, self._names)
            self._torque = any(
                self.bus.read(sid, s.table["torque_enable"]) for sid, s in self._servos.items()
            )
            if self.return_delay_zero:
                self.notes += set_return_delay_zero(self.bus, self._servos, self._names)
        except BaseException:
            self.bus.close()
            raise
        return self

    def enable(self) -> None:
        """Safe start: hold every servo where it is, then enable torque.

        Reads present positions, writes them as goal positions (acknowledged WRITEs, read
        back to be sure), sets the velocity limits, and only then enables torque, so the arm
        does not jump. Clears a previous fault if the servos no longer report alarms.

        Raises:
            ServoAlarm: a servo reports an alarm (torque stays off).
            ServoBusError: the bus failed (torque stays off where it was off).
        """
        self.open()
        rb = self._read_back(raise_alarms=False)
        alarms = rb.alarms()
        if alarms:
            err = ServoAlarm(alarms, self._names)
            self._fault = err
            raise err
        for sid in self._servos:
            self.bus.write(sid, self._goal_reg, rb.ticks[sid])
        check = self._read_back(raise_alarms=False)
        check_goals(self._goal_reg, rb.ticks, check.goal, self._names)
        if self.limit_velocity:
            self.notes += write_motion_profile(self.bus, self._servos, self._names)
        for sid, s in self._servos.items():
            self.bus.write(sid, s.table["torque_enable"], 1)
        self._torque = True
        self._armed = True
        self._fault = None
        self._q_cmd = np.array([j.ticks_to_rad(rb.ticks[j.id]) for j in self._joints])
        self._gripper_ticks = rb.ticks[self.servo_map.gripper.id]
        self._t_cmd = self.clock.now()
        self._last = check

    def disable(self) -> None:
        """Torque off on every servo (the arm goes limp)."""
        self.open()
        errors = torque_off_all(self.bus, self._servos)
        self._torque = self._armed = False
        if errors:
            raise errors[0]

    def _hold_all(self) -> list[PickerError]:
        """Goal = present on every servo, torque left on (acknowledged writes)."""
        errors: list[PickerError] = []
        try:
            rb = self._read_back(raise_alarms=False)
        except PickerError as e:
            errors.append(e)
            rb = self._last
        return errors + write_each(self.bus, self._goal_reg, rb.ticks)

    def stop(self) -> list[PickerError]:
        """Stop as the servo map's ``on_stop`` says: hold position, or disable torque.

        Acts only on an arm this object enabled: a read-only session (``picker hw status``)
        never changes what the servos do. Best effort: every servo is tried; the errors met
        are returned, not raised.
        """
        if not self.bus.is_open or not self._armed:
            return []
        try:
            self.bus.recover()  # the stop may follow an interrupted transaction
        except PickerError as e:  # the port is gone: nothing can reach the servos
            return [e]
        if self.servo_map.on_stop == "disable":
            errors = torque_off_all(self.bus, self._servos)
            self._torque = self._armed = False
            return errors
        return self._hold_all()

    def detach(self) -> None:
        """Close the port and leave the servos as they are (``picker hw torque on``)."""
        self._armed = False
        self.bus.close()

    def close(self) -> None:
        """Stop (``on_stop``) and close the port. Raises the first stop error, if any."""
        if not self.bus.is_open:
            return
        try:
            errors = self.stop()
        finally:
            self.bus.close()
        if errors:
            raise errors[0]

    # -- cycles ------------------------------------------------------------------------------

    def _read_back(
        self, *, raise_alarms: bool = True, layouts: dict[int, ServoLayout] | None = None
    ) -> Readback:
        """One group read of every servo's read-back span; decodes alarms by name."""
        layouts = layouts or self._servos
        replies = self.bus.read_spans({sid: s.span for sid, s in layouts.items()})
        rb = decode_readback(
            layouts, replies, lambda sid, name: self.bus.read(sid, layouts[sid].table[name])
        )
        self._last = rb
        alarms = rb.alarms()
        if alarms:
            err = ServoAlarm(alarms, self._names)
            self._fault_stop(err)
            if raise_alarms:
                raise err
        return rb

    def _fault_stop(self, err: PickerError) -> None:
        """Record a fault and stop the arm (best effort; the fault is what gets raised)."""
        first = self._fault is None
        self._fault = err
        if first:
            self.stop()
