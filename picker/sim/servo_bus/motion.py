"""The motion model behind an emulated servo: its horn follows the goal, pushes, and warms.

The goal is followed by a profile reference: a trapezoid under the profile velocity (P2) /
moving speed (P1), never faster than the MX-28's no-load speed, and the profile
acceleration (P2) / goal acceleration (P1), 0 meaning unlimited; the horn is at the
reference unless something is in its way (an *obstacle*, e.g. a block between the gripper's
fingers), where it stalls. The registers then read as an MX-28's do:

- present load: the position controller's push, proportional gain x (reference - horn) in
  the servo's own PWM units, saturating at its torque limit (a stalled servo reports about
  its torque limit), plus what the world puts on the horn (``external_load``) and a little
  friction while it moves. Free motion at rest reads about 0.
- present temperature: a first-order rise towards ``AMBIENT_C + THERMAL_RISE_C * |load|``
  with time constant ``THERMAL_TAU_S`` (minutes: a held squeeze warms the servo slowly).
- moving: the profile is in progress (the reference has not reached the goal); a servo
  stalled on an obstacle has finished its profile, so it reads not moving, and not in
  position (P2 Moving Status).

Every register value goes through :mod:`picker.dynamixel.units`, every tick/radian
conversion through :func:`picker.dynamixel.servo_map.tick_rad`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from picker.dynamixel.control_table import ControlTable
from picker.dynamixel.servo_map import tick_rad
from picker.dynamixel.units import from_si, to_si

#: MX-28 no-load speed at 12 V (datasheet: 55 rpm); neither protocol's limits go faster.
NO_LOAD_RPM = 55.0
_NO_LOAD_RAD_S = NO_LOAD_RPM * 2 * math.pi / 60.0
#: Room temperature the servos start at and cool towards [degC].
AMBIENT_C = 30.0
#: Thermal time constant of the motor case [s]; and the rise at full load [degC].
THERMAL_TAU_S = 120.0
THERMAL_RISE_C = 45.0
#: Load of friction at the no-load speed (fraction of max torque).
FRICTION_LOAD = 0.15
#: Period of the motion model's steps [s].
STEP_PERIOD_S = 0.005

#: ``obstacle(servo_id, ticks)``: where the horn, on its way to ``ticks``, is blocked
#: instead (ticks), or None when nothing is in its way.
Obstacle = Callable[[int, float], float | None]


class ServoMotion:
    """The motion half of :class:`~picker.sim.servo_bus.servo.EmulatedServo` (a mixin: it
    reads and writes the servo's registers by name)."""

    table: ControlTable
    model: str
    protocol: float
    lock: threading.RLock
    external_load: float
    obstacle: Obstacle | None
    travel: tuple[float, float] | None
    _alarms: set[str]
    _pos: float  # horn [ticks]
    _ref: float  # profile reference [ticks]: where a free horn would be
    _ref_v: float  # its velocity [ticks/s]
    _vel: float  # horn [ticks/s]
    _load: float  # fraction of max torque, + counter-clockwise (increasing ticks)
    _temp: float  # degC
    _voltage: float  # V
    _elapsed: float  # s

    @property
    def id(self) -> int:
        raise NotImplementedError

    def register_value(self, name: str, default: int = 0) -> int:
        raise NotImplementedError

    def _raw_write(self, name: str, value: int) -> None:
        raise NotImplementedError

    def _update_alarm_registers(self) -> None:
        raise NotImplementedError

    def _si(self, name: str) -> float:
        return to_si(self.table[name], self.register_value(name))

    def speed_limit(self) -> float:
        """Speed the goal is followed at [ticks/s]: moving speed (P1, 0 = no-load speed) or
        profile velocity (P2, 0 = velocity limit), never above the no-load speed."""
        if self.protocol < 2:
            v = (
                self._si("moving_speed")
                if self.register_value("moving_speed") & 0x3FF
                else _NO_LOAD_RAD_S
            )
        else:
            name = (
                "profile_velocity" if self.register_value("profile_velocity") else "velocity_limit"
            )
            v = self._si(name)
        return min(abs(v), _NO_LOAD_RAD_S) / tick_rad(self.model)

    def acceleration_limit(self) -> float:
        """The profile's acceleration [ticks/s^2]; 0 when unlimited (register value 0)."""
        name = "goal_acceleration" if self.protocol < 2 else "profile_acceleration"
        if not self.table.has(name) or not self.register_value(name):
            return 0.0
        return self._si(name) / tick_rad(self.model)

    def torque_limit(self) -> float:
        """The most the servo pushes with [fraction of max torque]."""
        if self.table.has("torque_limit"):
            return min(1.0, self._si("torque_limit"))
        return min(1.0, self._si("pwm_limit"))

    def push_per_tick(self) -> float:
        """The position controller's output per tick of position error [fraction of max
        torque]: P1 ``p_gain / 8``, P2 ``position_p_gain / 128``, in PWM counts per tick."""
        if self.protocol < 2:
            return self.register_value("p_gain") / 8.0 * to_si(self.table["torque_limit"], 1)
        return self.register_value("position_p_gain") / 128.0 * to_si(self.table["pwm_limit"], 1)

    def hold(self) -> None:
        """The profile stops where the horn is (torque off, power on, a new position)."""
        self._ref = self._pos
        self._ref_v = 0.0
        self._vel = 0.0

    def step(self, dt: float) -> None:
        """Advance the motion model by ``dt`` seconds and publish present_* registers."""
        if dt <= 0:
            return
        with self.lock:
            self._elapsed += dt
            if self.register_value("torque_enable") == 1:
                self._move(dt)
            else:
                self.hold()
                self._load = 0.0
            # First-order thermal model towards ambient + rise * |load| (exact for any dt).
            target = AMBIENT_C + THERMAL_RISE_C * abs(self._load)
            self._temp += (target - self._temp) * (1.0 - math.exp(-dt / THERMAL_TAU_S))
            too_hot = self._temp > self.register_value("temperature_limit", 80)
            if too_hot and "overheating" not in self._alarms:
                self._alarms.add("overheating")
                self._update_alarm_registers()
            self._publish()

    def _move(self, dt: float) -> None:
        goal = float(self.register_value("goal_position"))
        if self.protocol < 2:
            goal = min(max(goal, 0.0), float(self.table.resolution - 1))
        self._profile(goal, dt)
        blocked = self.obstacle(self.id, self._ref) if self.obstacle is not None else None
        pos = self._ref if blocked is None else float(blocked)
        if self.travel is not None:  # a hard stop holds the horn as an obstacle does
            pos = min(max(pos, self.travel[0]), self.travel[1])
        self._vel = (pos - self._pos) / dt
        self._pos = pos
        v_frac = self._vel * tick_rad(self.model) / _NO_LOAD_RAD_S
        push = self.push_per_tick() * (self._ref - self._pos)
        limit = self.torque_limit()
        push = max(-limit, min(limit, push))
        self._load = max(-1.0, min(1.0, self.external_load + push + FRICTION_LOAD * v_frac))

    def _profile(self, goal: float, dt: float) -> None:
        """Move the reference one step towards ``goal`` under the speed and acceleration
        limits (the same discrete-time profile as the simulated arm's joints)."""
        vmax, amax = self.speed_limit(), self.acceleration_limit()
        e = goal - self._ref
        if amax <= 0:  # unlimited acceleration: constant speed
            step = max(-vmax * dt, min(vmax * dt, e))
            self._ref += step
            self._ref_v = step / dt
            return
        # Fastest speed that can still stop at the goal decelerating at amax, in discrete
        # time (the continuous sqrt(2 a |e|) arrives too fast and stops with a jolt).
        a_dt = amax * dt
        v_stop = 0.5 * (math.sqrt(a_dt * a_dt + 8 * amax * abs(e)) - a_dt)
        v_des = math.copysign(min(vmax, v_stop), e)
        self._ref_v += max(-a_dt, min(a_dt, v_des - self._ref_v))
        step = self._ref_v * dt
        if abs(step) >= abs(e):
            self._ref, self._ref_v = goal, 0.0
        else:
            self._ref += step

    def _publish(self) -> None:
        """Write the model's state into the present_* registers."""
        pos = round(self._pos)
        vel = self._vel * tick_rad(self.model)  # rad/s
        t = self.table
        if self.protocol < 2:
            self._raw_write("present_position", min(max(pos, 0), 0xFFFF))
            self._raw_write("present_speed", from_si(t["present_speed"], vel))
            self._raw_write("present_voltage", from_si(t["present_voltage"], self._voltage))
        else:
            self._raw_write("present_position", pos)
            self._raw_write("present_velocity", from_si(t["present_velocity"], vel))
            self._raw_write(
                "present_input_voltage", from_si(t["present_input_voltage"], self._voltage)
            )
            self._raw_write("position_trajectory", round(self._ref))
            self._raw_write("velocity_trajectory", from_si(t["velocity_trajectory"], vel))
        if t.has("present_load"):
            self._raw_write("present_load", from_si(t["present_load"], self._load))
        else:  # X-series report current: full load ~ the current limit.
            self._raw_write(
                "present_current", round(self._load * self.register_value("current_limit"))
            )
        self._raw_write("present_temperature", round(self._temp))
        goal = self.register_value("goal_position")
        moving = self.register_value("torque_enable") == 1 and (
            abs(goal - self._ref) >= 0.5 or self._ref_v != 0.0
        )
        self._raw_write("moving", int(moving))
        if t.has("moving_status"):
            in_position = abs(goal - self._pos) < 0.5
            self._raw_write("moving_status", int(in_position) | (int(moving) << 1))
        self._raw_write("realtime_tick", int(self._elapsed * 1000) % 32768)
