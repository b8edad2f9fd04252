"""The driver's safe-start steps and command limits: nothing here moves the arm.

* :func:`bus_settings`: the one protocol and baud rate a servo map's servos share (a bus
  speaks one of each), and the one goal register a Sync Write can reach them all by.
* :func:`check_servos`: PING every servo and compare its model number with its control
  table's; every missing or wrong servo is listed at once.
* :func:`set_return_delay_zero` and :func:`write_motion_profile`: the EEPROM / RAM settings
  the driver relies on, in each model's own registers and units.
* :func:`check_goals`: the goals written before torque on read back as written.
* :func:`limit_command`: a joint command clamped to the limits (and step-limited).

The motion profile: velocity limit (``profile_velocity``; ``moving_speed`` on Protocol 1.0)
from each joint's ``max_velocity`` and acceleration (``profile_acceleration``;
``goal_acceleration``) from its ``max_acceleration``, the registers found in the model's
control table, rounded down so the servo never exceeds the servo map's limits.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from picker.dynamixel.control_table import (
    ACCELERATION_LIMIT_REGISTERS,
    VELOCITY_LIMIT_REGISTERS,
    Register,
)
from picker.dynamixel.servo_map import ServoMap
from picker.dynamixel.units import limit_counts
from picker.errors import ConfigError, PickerError, servo_label
from picker.hardware.bus import DynamixelBus, ServoBusError, ServoSetupError
from picker.hardware.errors import EchoingPortError
from picker.hardware.readback import ServoLayout


def bus_settings(
    servo_map: ServoMap, servos: Mapping[int, ServoLayout]
) -> tuple[float, int, Register]:
    """The bus's protocol, baud rate and goal register for a servo map.

    Raises:
        ConfigError: the servos mix protocols or baud rates, or their goal registers differ.
    """
    cfgs = servo_map.servos
    protocols = sorted({s.protocol for s in cfgs})
    if len(protocols) > 1:
        raise ConfigError(
            servo_map.path,
            "one bus speaks one protocol, but the servos use "
            + ", ".join(
                f"{p} ({', '.join(s.name for s in cfgs if s.protocol == p)})" for p in protocols
            ),
            key="protocol",
        )
    bauds = sorted({s.baud for s in cfgs})
    if len(bauds) > 1:
        raise ConfigError(servo_map.path, f"one bus runs at one baud rate, got {bauds}", key="baud")
    goal_regs = {
        (v.table["goal_position"].addr, v.table["goal_position"].size) for v in servos.values()
    }
    if len(goal_regs) > 1:
        raise ConfigError(
            servo_map.path,
            f"one Sync Write needs goal_position at one address, models differ: {goal_regs}",
            key="model",
        )
    return protocols[0], bauds[0], next(iter(servos.values())).table["goal_position"]


def check_servos(
    bus: DynamixelBus, servos: Mapping[int, ServoLayout], names: Mapping[int, str]
) -> None:
    """PING every servo and check its model number.

    Raises:
        ServoSetupError: every missing or wrong-model servo, by ID.
    """
    missing: dict[int, str] = {}
    wrong: dict[int, tuple[int, int]] = {}
    for sid, s in servos.items():
        try:
            number = bus.ping(sid)
        except ServoBusError as e:
            missing[sid] = e.result
            continue
        if number != s.table.model_number:
            wrong[sid] = (number, s.table.model_number)
    if missing or wrong:
        if bus.echoes():
            raise EchoingPortError(bus.port_name)
        raise ServoSetupError(
            bus.port_name, missing, wrong, names, protocol=bus.protocol, baud=bus.baud
        )


def set_return_delay_zero(
    bus: DynamixelBus, servos: Mapping[int, ServoLayout], names: Mapping[int, str]
) -> list[str]:
    """Return delay time 0 on every servo (the factory 500 us per status packet dominates a
    cycle); returns notes on the servos left as they were."""
    notes = []
    for sid, s in servos.items():
        reg = s.table["return_delay_time"]
        if bus.read(sid, reg) == 0:
            continue
        if reg.area == "EEPROM" and bus.read(sid, s.table["torque_enable"]):
            # Protocol 2.0 locks EEPROM while torque is on; do not drop a held arm for it.
            notes.append(
                f"servo {servo_label(sid, names)}: return delay left as is "
                "(EEPROM is locked while torque is on)"
            )
            continue
        bus.write(sid, reg, 0)
    return notes


def write_motion_profile(
    bus: DynamixelBus, servos: Mapping[int, ServoLayout], names: Mapping[int, str]
) -> list[str]:
    """Each servo's velocity and acceleration limits from the servo map, in the model's own
    registers and units; returns notes on the models that lack such a register."""
    notes = []
    for sid, s in servos.items():
        for regs, value in (
            (VELOCITY_LIMIT_REGISTERS, s.cfg.max_velocity),
            (ACCELERATION_LIMIT_REGISTERS, s.cfg.max_acceleration),
        ):
            name = next((n for n in regs if s.table.has(n)), None)
            if name is None:
                notes.append(f"servo {servo_label(sid, names)}: none of {regs}")
                continue
            reg = s.table[name]
            bus.write(sid, reg, limit_counts(reg, value))
    return notes


def write_each(bus: DynamixelBus, reg: Register, values: Mapping[int, int]) -> list[PickerError]:
    """An acknowledged WRITE of ``reg`` to every servo in ``values``; best effort: every
    servo is tried, the errors met are returned."""
    errors: list[PickerError] = []
    for sid, value in values.items():
        try:
            bus.write(sid, reg, value)
        except PickerError as e:
            errors.append(e)
    return errors


def torque_off_all(bus: DynamixelBus, servos: Mapping[int, ServoLayout]) -> list[PickerError]:
    """Torque off on every servo, best effort (the errors met are returned)."""
    errors: list[PickerError] = []
    for sid, s in servos.items():
        errors += write_each(bus, s.table["torque_enable"], {sid: 0})
    return errors


def check_goals(
    reg: Register, written: Mapping[int, int], read: Mapping[int, int], names: Mapping[int, str]
) -> None:
    """Raise unless every goal reads back as written (before torque goes on).

    Raises:
        ServoBusError: naming the first servo whose goal differs.
    """
    for sid, value in written.items():
        if read[sid] != value:
            raise ServoBusError(
                (sid,), f"WRITE {reg.name}", f"goal reads back {read[sid]}, wrote {value}", 0, names
            )


def limit_command(
    q: NDArray[np.float64],
    q_prev: NDArray[np.float64],
    dt: float,
    vmax: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    max_step_dt: float | None,
) -> NDArray[np.float64]:
    """Joint command ``q`` [rad] clamped to ``[lower, upper]``; with ``max_step_dt`` also at
    most ``vmax * min(dt, max_step_dt)`` from ``q_prev`` (``dt`` [s] since it was sent).

    >>> one = np.ones(1)
    >>> limit_command(3 * one, 0 * one, 1.0, one, -one, 2 * one, max_step_dt=0.1)
    array([0.1])
    >>> limit_command(3 * one, 0 * one, 1.0, one, -one, 2 * one, max_step_dt=None)
    array([2.])

    Raises:
        ValueError: ``q`` has the wrong shape or is not finite.
    """
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != q_prev.shape:
        raise ValueError(f"expected {q_prev.size} joint angles, got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"joint command is not finite: {q}")
    if max_step_dt is not None:
        step = vmax * min(dt, max_step_dt)
        q = np.clip(q, q_prev - step, q_prev + step)
    return np.clip(q, lower, upper)
