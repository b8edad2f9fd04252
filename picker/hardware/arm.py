"""The Dynamixel arm over serial: the :class:`picker.interfaces.Arm` contract on the SDK.

:class:`DynamixelArm` maps the servo map's joints onto one :class:`DynamixelBus`: radians
<-> ticks through each joint's :class:`~picker.dynamixel.servo_map.JointServo`, per-model
registers from :func:`picker.dynamixel.control_table.control_table` (no model branches
here), a safe start (ping and model check of every servo; present position written as goal
before torque is enabled), one Sync Write of all goals per cycle, and a read-back of present
position, load, temperature and hardware error status every cycle
(:mod:`picker.hardware.readback`). Alarms raise :class:`picker.errors.ServoAlarm` and stop
the arm as the servo map's ``on_stop`` says. Opening, the safe start and the stop are
:class:`picker.hardware.session.ArmSession`'s.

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

import math

import numpy as np
from numpy.typing import NDArray

from picker.errors import ArmNotEnabledError, ServoAlarm
from picker.hardware.bus import ServoBusError
from picker.hardware.readback import Readback, gripper_state, servo_statuses
from picker.hardware.session import ArmSession
from picker.hardware.setup import limit_command
from picker.interfaces import ArmStatus, GripperState, wait_until_arrived


class DynamixelArm(ArmSession):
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
        """Set the gripper's opening [m] (clamped to its range) and run one cycle.

        Raises:
            ValueError: ``opening`` is NaN (infinities clamp).
        """
        if math.isnan(opening):
            raise ValueError(f"gripper opening must be a number, got {opening}")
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
