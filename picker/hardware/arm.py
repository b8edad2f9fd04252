"""The Dynamixel arm over serial: the :class:`picker.interfaces.Arm` contract on the SDK.

:class:`DynamixelArm` maps the servo map's joints onto one :class:`DynamixelBus`: radians
<-> ticks through each joint's :class:`~picker.dynamixel.servo_map.JointServo`, per-model
registers from :func:`picker.dynamixel.control_table.control_table` (no model branches
here), a safe start (ping and model check of every servo; present position written as goal
before torque is enabled), one Sync Write of all goals per cycle, and a read-back of present
position, load, temperature and hardware error status every cycle
(:mod:`picker.hardware.readback`). Alarms raise :class:`picker.errors.ServoAlarm` and stop
the arm as the servo map's ``on_stop`` says.

Lost broadcast writes: a Sync Write has no status packet, so a dropped or corrupted one is
invisible on the wire. The read-back span includes ``goal_position``; when a servo's goal
differs from the one just sent the write is counted as lost and sent again.

Never jumping: at enable, before torque, each servo's own velocity and acceleration limits
are set from the servo map (:func:`picker.hardware.setup.write_motion_profile`), so any goal
is approached at most that fast, in firmware, even if the host stalls mid-move; and one
``command_positions(q)`` moves the arm all the way to ``q``, as the simulated arm's does.
Every command is clamped to the joint limits (goal ticks never past them). A host-side step
limit is available as well (``max_step_dt``); with it the caller must command every cycle
to get anywhere, so it is off by default.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from picker.clock import WallClock
from picker.dynamixel.servo_map import ServoMap
from picker.errors import ArmNotEnabledError, PickerError, ServoAlarm
from picker.hardware.bus import BusStats, DynamixelBus, ServoBusError
from picker.hardware.ports import SDK_LATENCY_MS
from picker.hardware.readback import (
    STATUS_REGISTERS,
    Readback,
    ServoLayout,
    decode_readback,
    gripper_state,
    servo_statuses,
)
from picker.hardware.setup import (
    bus_settings,
    check_goals,
    check_servos,
    limit_command,
    set_return_delay_zero,
    torque_off_all,
    write_each,
    write_motion_profile,
)
from picker.interfaces import ArmStatus, Clock, GripperState, wait_until_arrived


class DynamixelArm:
    """The arm's servos on one Dynamixel bus, as an :class:`picker.interfaces.Arm`.

    Usage::

        with DynamixelArm(load_servo_map("hardware/arm4.toml")) as arm:
            arm.enable()                      # safe start: nothing moves
            arm.command_positions(q)          # one cycle: sync write + read back

    Args:
        servo_map: joints, gripper, port, ``on_stop``.
        port: serial device; default the servo map's.
        retries: per transaction (timeouts, corrupt packets, lost broadcast writes).
        latency_ms: USB latency allowance in status timeouts (SDK default 16 ms; a
            pseudo-terminal or an adapter at 1 ms latency can use less).
        clock: time base (wall clock on hardware).
        return_delay_zero: set each servo's return delay time to 0 at open (the factory
            500 us per status packet dominates a cycle). EEPROM: skipped while torque is on.
        limit_velocity: at enable, set each servo's velocity and acceleration profile from
            the joint's ``max_velocity`` and ``max_acceleration`` (see the module docstring).
        max_step_dt: host-side step limit, off when None: each command at most
            ``max_velocity * min(dt, max_step_dt)`` from the previous one.
    """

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

    def __enter__(self) -> DynamixelArm:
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

    def open(self) -> DynamixelArm:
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

    def _cycle(self, goals: dict[int, int]) -> Readback:
        """Sync write of all goals, then read back; resend a write the servos did not get."""
        attempt = 0
        while True:
            self.bus.sync_write(self._goal_reg, goals)
            rb = self._read_back()
            lost = [sid for sid, g in goals.items() if rb.goal[sid] != g]
            if not lost:
                return rb
            self.bus.count_lost_write(lost, self._goal_reg, attempt)
            attempt += 1

    def _run_cycle(self, goals: dict[int, int]) -> Readback:
        if self._fault is not None:
            raise self._fault
        if not self._armed:
            raise ArmNotEnabledError(
                f"arm {self.servo_map.name} is not enabled (torque off): call enable() first"
            )
        try:
            return self._cycle(goals)
        except ServoAlarm:
            raise  # already stopped in _read_back
        except ServoBusError as e:
            self._fault_stop(e)
            raise

    def _goals(self) -> dict[int, int]:
        # The tick nearest each command, but never one past a limit (rounding may cross it).
        goals = {j.id: j.goal_ticks(q) for j, q in zip(self._joints, self._q_cmd, strict=True)}
        goals[self.servo_map.gripper.id] = self._gripper_ticks
        return goals

    def limit_command(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The command actually sent for ``q`` [rad]: clamped to the limits (and
        step-limited from the last one when ``max_step_dt`` is set), shape (n_joints,)."""
        dt = max(self.clock.now() - self._t_cmd, 0.0)
        return limit_command(
            q, self._q_cmd, dt, self._vmax, self._lower, self._upper, self.max_step_dt
        )

    def command_positions(self, q: NDArray[np.float64]) -> None:
        """One control cycle: send joint goals ``q`` [rad] (clamped to the limits), read back.

        All goals, the gripper's included, go out in one Sync Write. The servos run to the
        goal at the servo map's velocity and acceleration (their own profile, set at
        enable), so one call moves the arm all the way; calling every cycle with the next
        set-point is the normal use.

        Raises:
            ServoAlarm: a servo raised an alarm (the arm was stopped).
            ServoBusError: the bus failed after its retries (the arm was stopped).
        """
        q_cmd = self.limit_command(q)
        if self._fault is not None:
            raise self._fault
        self._q_cmd = q_cmd
        self._t_cmd = self.clock.now()
        self._run_cycle(self._goals())

    def set_gripper(self, opening: float) -> None:
        """Set the gripper's opening [m] (clamped to its range) and run one cycle."""
        g = self.servo_map.gripper
        lo, hi = g.limit_ticks()
        self._gripper_ticks = min(max(g.opening_to_ticks(opening), lo), hi)
        self._run_cycle(self._goals())

    def read_gripper(self) -> GripperState:
        """The gripper read now: measured opening [m], squeeze (> 0 pressing closed, as a
        fraction of the servo's maximum torque), commanded opening [m], still moving.

        Raises:
            ServoAlarm: a servo reports an alarm (the arm is stopped) and none was known.
        """
        self.open()
        rb = self._read_back(raise_alarms=self._fault is None)
        return gripper_state(self.servo_map.gripper, rb, self._gripper_ticks)

    def is_moving(self) -> bool:
        """Whether any servo, read now, is still running its profile towards its goal
        (the ``moving`` register; present vs goal by more than a tick where a model lacks
        it). A servo stalled on an obstacle has finished: it is not moving."""
        self.open()
        rb = self._read_back(raise_alarms=self._fault is None)
        return any(rb.moving.values())

    def read_positions(self) -> NDArray[np.float64]:
        """Joint angles [rad] read now, shape (n_joints,).

        Raises:
            ServoAlarm: a servo reports an alarm (the arm is stopped) and none was known.
        """
        self.open()
        rb = self._read_back(raise_alarms=self._fault is None)
        return np.array([j.ticks_to_rad(rb.ticks[j.id]) for j in self._joints])

    @property
    def positions(self) -> NDArray[np.float64]:
        """Joint angles [rad] from the last read-back (no bus traffic)."""
        return np.array(
            [j.ticks_to_rad(self._last.ticks.get(j.id, j.zero_offset_ticks)) for j in self._joints]
        )

    @property
    def commanded(self) -> NDArray[np.float64]:
        """The last joint command sent [rad], after step limit and clamping."""
        return self._q_cmd.copy()

    def present_ticks(self) -> dict[int, int]:
        """Servo ID -> present position [ticks], read now (works with torque off)."""
        return dict(self._read_back(raise_alarms=False).ticks)

    def status(self) -> ArmStatus:
        """Read every servo now: position, temperature, load, torque, decoded errors.

        A servo alarm stops the arm (as ``on_stop`` says) but is reported, not raised.
        """
        self.open()
        rb = self._read_back(raise_alarms=False, layouts=self._status_servos)
        return servo_statuses(self._servos, rb, self._torque)

    def move_to(
        self,
        q: NDArray[np.float64],
        *,
        timeout: float = 10.0,
        tol: float = 0.01,
        period: float = 0.01,
    ) -> NDArray[np.float64]:
        """Command ``q`` cycle after cycle (every ``period`` s) until every joint is within
        ``tol`` [rad] of it and the servos have stopped (their moving flags, read in the
        same cycle), so the arm is at rest when it returns
        (:func:`picker.interfaces.wait_until_arrived`).

        ``q`` is clamped to the limits first, so a target beyond them ends at the limit.

        Returns:
            the joint angles read on the last cycle [rad].

        Raises:
            MotionTimeoutError: not there within ``timeout`` seconds (the arm holds its
                last command), naming the joint furthest from its target.
            ArmNotEnabledError, ServoAlarm, ServoBusError: as :meth:`command_positions`.
        """
        target = np.clip(np.asarray(q, dtype=float), self._lower, self._upper)

        def cycle() -> tuple[NDArray[np.float64], bool]:
            self.command_positions(target)
            return self.positions, any(self._last.moving.values())

        return wait_until_arrived(
            cycle, target, self.joint_names, self.clock, timeout=timeout, tol=tol, period=period
        )
