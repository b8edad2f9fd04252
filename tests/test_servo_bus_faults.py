"""Faults the fault-soak bench injects on the emulated bus, and how the driver takes them
(issue 15, item 10): a servo alarm mid-move, and the port vanishing and coming back.

Each must reach the task as an :class:`~picker.errors.ArmError` (the task goes to FAULT),
and a new session must be able to open the port again afterwards.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from picker.clock import SimClock
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import ArmError, ServoAlarm
from picker.hardware import DynamixelArm, PortNotFoundError
from picker.hardware.errors import PortLostError
from picker.paths import data_path
from picker.sim.servo_bus import ServoBusEmulator, ServoBusEmulatorError

ARM4 = load_servo_map(data_path("hardware", "arm4.toml"))  # MX-28, Protocol 1.0
ARM5 = load_servo_map(data_path("hardware", "arm5.toml"))  # MX-28(2.0), Protocol 2.0
MAPS = pytest.mark.parametrize("servo_map", [ARM4, ARM5], ids=["arm4-P1", "arm5-P2"])
#: A status timeout of 202 ms on the pty tests: in time on a machine with saturated cores.
LATENCY_MS = 100.0


def _target(servo_map) -> np.ndarray:
    return np.array([0.5, -0.4, 0.5, 0.3, 0.5][: len(servo_map.joints)])


@MAPS
def test_alarm_mid_move_is_an_arm_error_and_a_new_session_recovers(servo_map) -> None:
    clock = SimClock()
    j = servo_map.joints[1]
    with ServoBusEmulator(servo_map, clock=clock, transport="local") as emu:
        with DynamixelArm(servo_map, port=emu.port, clock=clock) as arm:
            arm.enable()
            arm.command_positions(_target(servo_map))
            clock.sleep(0.2)
            assert arm.is_moving()  # mid-move
            emu.inject_alarm(j.id, 0x20)  # overload, as the servo reports it on either protocol
            assert emu.servos[j.id].read("torque_enable") == 0  # the MX-28's own shutdown
            with pytest.raises(ServoAlarm) as ei:
                arm.command_positions(_target(servo_map))
            assert isinstance(ei.value, ArmError)
            assert ei.value.alarms[j.id] == ("overload",) and j.name in str(ei.value)
            assert isinstance(arm.faulted, ServoAlarm)
        # A new session opens the port; the servo still reports the alarm until it is cleared.
        with DynamixelArm(servo_map, port=emu.port, clock=clock) as arm:
            status = {s.servo_id: s for s in arm.status().servos}
            assert status[j.id].errors == ("overload",)
            with pytest.raises(ServoAlarm):
                arm.enable()
            emu.clear_alarm(j.id)
            arm.enable()
            pos = arm.move_to(_target(servo_map), timeout=10.0)
            np.testing.assert_allclose(pos, _target(servo_map), atol=0.01)


def test_alarm_bits_must_be_alarms_of_the_protocol() -> None:
    with ServoBusEmulator(ARM4, transport="local") as emu:
        with pytest.raises(ServoBusEmulatorError, match="0x08"):
            emu.inject_alarm(1, 0x08)  # P1's range bit: an instruction's result, no alarm
        with pytest.raises(ServoBusEmulatorError, match="no servo with ID 9"):
            emu.inject_alarm(9, "overload")
        with pytest.raises(ServoBusEmulatorError, match="encoder"):
            emu.inject_alarm(1, "encoder")  # a P2 alarm
        emu.inject_alarm(2, 0x24)  # overheating and overload
        assert emu.servos[2].alarms == {"overheating", "overload"}


def _wait_for(path: Path, timeout: float = 3.0) -> None:
    t0 = time.monotonic()
    while not os.path.exists(path):
        assert time.monotonic() - t0 < timeout, f"{path} did not come back"
        time.sleep(0.01)


@MAPS
def test_port_vanishing_is_an_arm_error_and_the_port_reopens(servo_map, tmp_path) -> None:
    """The pty closes under an enabled arm and comes back at the same path (the link)."""
    link = tmp_path / "ttyDXL"
    with ServoBusEmulator(servo_map, link=link) as emu:
        arm = DynamixelArm(servo_map, port=str(link), latency_ms=LATENCY_MS)
        arm.enable()
        before = arm.present_ticks()
        emu.drop_port(0.3)
        with pytest.raises(PortLostError) as ei:
            for _ in range(50):  # the first read after the close may still see buffered bytes
                arm.read_positions()
        assert isinstance(ei.value, ArmError) and str(link) in str(ei.value)
        with pytest.raises(PortLostError):
            arm.close()  # the stop could not reach the servos: said, not hidden
        with pytest.raises(PortNotFoundError):  # while it is gone
            DynamixelArm(servo_map, port=str(link)).open()
        _wait_for(link)
        # The same object opens again, and so does a new session; the servos kept their state.
        arm.open()
        assert arm.present_ticks() == before
        arm.close()
        with DynamixelArm(servo_map, port=str(link), latency_ms=LATENCY_MS) as again:
            again.enable()
            pos = again.move_to(_target(servo_map), timeout=10.0)
            np.testing.assert_allclose(pos, _target(servo_map), atol=0.01)


def test_port_vanishing_on_the_in_process_port() -> None:
    """The same on ``emu://``: the URL stays, a port opened before the drop stays dead."""
    clock = SimClock()
    with ServoBusEmulator(ARM4, clock=clock, transport="local") as emu:
        arm = DynamixelArm(ARM4, port=emu.port, clock=clock)
        arm.enable()
        emu.drop_port()
        with pytest.raises(PortLostError):
            arm.read_positions()
        emu.restore_port()
        with pytest.raises(PortLostError):  # the old session's port is still the lost one
            arm.read_positions()
        with pytest.raises(PortLostError):
            arm.close()
        with DynamixelArm(ARM4, port=emu.port, clock=clock) as again:
            again.enable()
            again.move_to(_target(ARM4), timeout=10.0)


def test_emulator_stopped_and_restarted_answers_again(tmp_path) -> None:
    """The other HIL way for the port to vanish: the emulator stops and starts again."""
    link = tmp_path / "ttyDXL"
    emu = ServoBusEmulator(ARM4, link=link).start()
    try:
        with DynamixelArm(ARM4, port=str(link), latency_ms=LATENCY_MS) as arm:
            before = arm.present_ticks()
        emu.stop()
        assert not link.exists()
        emu.start()
        with DynamixelArm(ARM4, port=str(link), latency_ms=LATENCY_MS) as arm:
            assert arm.present_ticks() == before
            arm.enable()
    finally:
        emu.stop()
