"""The Dynamixel driver against the emulated bus, over a real pseudo-terminal.

Everything here goes through the official SDK and pyserial to ``picker.sim.servo_bus``,
answering on its in-process ``emu://`` port (most tests: no thread, so no answer is ever
late, however loaded the machine) or on a real pty (the safe start), so the bytes on the
line are the ones the real arm would see. Time is
the emulator's stepped clock (``SimClock``), shared with the driver: the servos move only
as the test's clock runs, so positions and speeds are exact, whatever the machine's load. Assertions
check the emulated servos' registers as well as what the driver reports, so a driver that
merely agrees with itself cannot pass.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from picker.clock import SimClock
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import (
    ArmFault,
    ArmNotEnabledError,
    ConfigError,
    MotionTimeoutError,
    ServoAlarm,
)
from picker.hardware import DynamixelArm, DynamixelBus, ServoBusError, ServoSetupError
from picker.hardware.ports import PortNotFoundError
from picker.interfaces import Arm
from picker.paths import data_path
from picker.sim.servo_bus import STEP_PERIOD_S, EmulatedServo, ServoBusEmulator

ARM4 = load_servo_map(data_path("hardware", "arm4.toml"))  # MX-28, Protocol 1.0
ARM5 = load_servo_map(data_path("hardware", "arm5.toml"))  # MX-28(2.0), Protocol 2.0
MAPS = pytest.mark.parametrize("servo_map", [ARM4, ARM5], ids=["arm4-P1", "arm5-P2"])

TIMEOUT_TEXT = "[TxRxResult] There is no status packet!"
CORRUPT_TEXT = "[TxRxResult] Incorrect status packet!"
TICK = 2 * math.pi / 4096
#: Most tests run on the emulator's in-process port: the SDK and pyserial as on a pty, but no
#: thread, so no answer is late however loaded the machine is.
LINK = "local"
#: USB latency allowance for the tests on a real pty: a status timeout of 202 ms, so a
#: machine with its cores saturated still answers in time.
LATENCY_MS = 100.0


def ticks(emu: ServoBusEmulator, name: str = "present_position") -> dict[int, int]:
    return {sid: s.read(name) for sid, s in emu.servos.items()}


def q_target(servo_map, values=(0.3, -0.25, 0.4, 0.15, 0.5)) -> np.ndarray:
    return np.array(values[: len(servo_map.joints)])


# -- safe start -------------------------------------------------------------------------------


@MAPS
def test_enable_does_not_move_the_arm(servo_map) -> None:
    """Goal = present before torque on: a stale goal in the servo must not make it jump."""
    start = {s.id: 1500 + 150 * s.id for s in servo_map.servos}
    clock = SimClock()
    with ServoBusEmulator(servo_map, initial_ticks=start, clock=clock) as emu:  # on a pty
        for s in emu.servos.values():
            s.write("goal_position", 3000)  # what a naive torque-on would run to
        with DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm:
            assert not arm.torque_enabled
            arm.enable()
            assert all(s.read("torque_enable") == 1 for s in emu.servos.values())
            assert ticks(emu, "goal_position") == start
            # Let the servos run for a while: nothing may move.
            for _ in range(20):
                arm.read_positions()
                arm.clock.sleep(0.01)
            assert ticks(emu) == start
            expected = [j.ticks_to_rad(start[j.id]) for j in servo_map.joints]
            np.testing.assert_allclose(arm.read_positions(), expected, atol=1e-12)
            # A first command equal to where the arm is keeps it there.
            arm.command_positions(np.array(expected))
            assert ticks(emu, "goal_position") == start


@MAPS
def test_enable_sets_return_delay_and_motion_profile(servo_map) -> None:
    """Velocity and acceleration limits in the servos' own units, from the control tables."""
    with ServoBusEmulator(servo_map) as emu:  # on a pty
        assert all(s.read("return_delay_time") == 250 for s in emu.servos.values())
        with DynamixelArm(servo_map, port=emu.port, latency_ms=LATENCY_MS) as arm:
            arm.enable()
        for s in servo_map.servos:
            e = emu.servos[s.id]
            assert e.read("return_delay_time") == 0
            if servo_map is ARM5:  # 0.229 rpm and 214.577 rev/min^2 per count
                v, a = e.read("profile_velocity"), e.read("profile_acceleration")
                assert v == math.floor(s.max_velocity * 60 / (2 * math.pi) / 0.229)
                assert a == math.floor(s.max_acceleration * 3600 / (2 * math.pi) / 214.577)
            else:  # 0.114 rpm and 8.583 deg/s^2 per count
                v, a = e.read("moving_speed"), e.read("goal_acceleration")
                assert v == math.floor(s.max_velocity * 60 / (2 * math.pi) / 0.114)
                assert a == math.floor(math.degrees(s.max_acceleration) / 8.583)
            assert v > 0 and a > 0  # 0 would mean "as fast as possible"


def test_missing_and_wrong_servos_are_listed_before_anything_moves() -> None:
    servos = [EmulatedServo(s.id, s.model) for s in ARM5.servos]
    servos[1] = EmulatedServo(2, "XM430-W350")  # model number 1020, the map says 30
    with ServoBusEmulator(servos, transport=LINK) as emu:
        emu.servos[4].silent = True
        emu.servos[6].silent = True
        arm = DynamixelArm(ARM5, port=emu.port, latency_ms=1.0)  # silence is expected
        with pytest.raises(ServoSetupError) as ei:
            arm.open()
        e = ei.value
        assert set(e.missing) == {4, 6}
        assert e.wrong_model == {2: (1020, 30)}
        msg = str(e)
        assert "4 (wrist_pitch)" in msg and "6 (gripper)" in msg
        assert "2 (shoulder) is model number 1020, expected 30" in msg
        assert not arm.bus.is_open
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())


def test_missing_port_lists_the_ports_that_exist() -> None:
    with ServoBusEmulator(ARM4) as emu:
        arm = DynamixelArm(ARM4, port="/dev/ttyUSB-picker-missing")
        with pytest.raises(PortNotFoundError) as ei:
            arm.open()
        assert "/dev/ttyUSB-picker-missing" in str(ei.value)
        assert emu.port in ei.value.available
        assert emu.port in str(ei.value)


def test_mixed_protocols_are_rejected() -> None:
    p2_gripper = replace(ARM4.gripper, model="MX-28(2.0)", protocol=2.0)
    mixed = replace(ARM4, gripper=p2_gripper)
    with pytest.raises(ConfigError, match="one protocol"):
        DynamixelArm(mixed)


# -- moving -----------------------------------------------------------------------------------


@MAPS
def test_moves_to_commanded_angles(servo_map) -> None:
    q = q_target(servo_map)
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        reached = arm.move_to(q, tol=0.005, timeout=5.0)
        np.testing.assert_allclose(reached, q, atol=0.005)
        np.testing.assert_allclose(arm.read_positions(), q, atol=0.005)
        # Independently of the driver's conversion: the servos' own ticks, with the servo
        # map's direction (shoulder is -1) and zero offset.
        present = ticks(emu)
        for j, qj in zip(servo_map.joints, q, strict=True):
            expected = j.zero_offset_ticks + j.direction * qj / TICK
            assert abs(present[j.id] - expected) <= 0.005 / TICK + 1, j.name
        assert arm.stats.failures == 0


@MAPS
def test_gripper_goes_with_the_sync_write(servo_map) -> None:
    g = servo_map.gripper
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        arm.set_gripper(g.max_opening)
        assert emu.servos[g.id].read("goal_position") == g.open_ticks
        arm.command_positions(arm.commanded)  # a joint cycle keeps the gripper's goal
        assert emu.servos[g.id].read("goal_position") == g.open_ticks
        arm.set_gripper(0.0)
        assert emu.servos[g.id].read("goal_position") == g.closed_ticks


@MAPS
def test_commands_are_clamped_to_the_limits(servo_map) -> None:
    """A command beyond a limit goes out as the last tick within it (the nearest tick to
    the limit may lie half a tick past it)."""
    far = np.array([10.0, -10.0, 10.0, -10.0, 10.0][: len(servo_map.joints)])
    limit = np.where(far > 0, servo_map.upper, servo_map.lower)
    inside = {}
    for j, f in zip(servo_map.joints, far, strict=True):
        lo, hi = j.limit_ticks()
        inside[j.id] = hi if (f > 0) == (j.direction > 0) else lo
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        arm.command_positions(far)
        assert {i: ticks(emu, "goal_position")[i] for i in inside} == inside
        reached = arm.move_to(far, tol=TICK)
        assert {i: ticks(emu, "goal_position")[i] for i in inside} == inside
        assert ticks(emu) == {**ticks(emu), **inside}
        np.testing.assert_allclose(reached, limit, atol=TICK)
        assert np.all(reached <= servo_map.upper + 1e-12)
        assert np.all(reached >= servo_map.lower - 1e-12)


@MAPS
def test_one_far_command_is_run_at_the_velocity_limit(servo_map) -> None:
    """No jump: a far goal goes out at once and the servos' own profile caps the speed."""
    target = q_target(servo_map, (1.5, -1.2, 1.5, 1.2, 1.5))
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        start_t = arm.clock.now()
        arm.command_positions(target)
        goal = ticks(emu, "goal_position")
        assert all(
            goal[j.id] == j.rad_to_ticks(q) for j, q in zip(servo_map.joints, target, strict=True)
        )
        arm.clock.sleep(0.2)
        q = arm.read_positions()
        elapsed = arm.clock.now() - start_t
        vmax = np.array([j.max_velocity for j in servo_map.joints])
        assert np.all(np.abs(q) > 0.2 * vmax * 0.2), "it moved"
        # The emulator integrates motion in 5 ms steps (STEP_PERIOD_S): allow one more.
        slack = vmax * STEP_PERIOD_S + 2 * TICK
        assert np.all(np.abs(q) <= vmax * elapsed + slack), "no faster than max_velocity"
        # One command is enough to get there, as with the simulated arm.
        t0 = arm.clock.now()
        while np.any(np.abs(arm.read_positions() - target) > 0.005):
            assert arm.clock.now() - t0 < 3.0
            arm.clock.sleep(0.02)


def test_host_side_step_limit() -> None:
    """With max_step_dt set, one command moves the goal by at most max_velocity * max_step_dt."""
    with (
        ServoBusEmulator(ARM4, clock=(clock := SimClock()), transport=LINK) as emu,
        DynamixelArm(ARM4, port=emu.port, max_step_dt=0.05, clock=clock) as arm,
    ):
        arm.enable()
        before = ticks(emu, "goal_position")
        arm.clock.sleep(0.3)  # a pause in the control loop licenses no bigger step
        arm.command_positions(np.array([2.0, 1.5, 2.0, 1.5]))
        after = ticks(emu, "goal_position")
        for j in ARM4.joints:
            step = abs(after[j.id] - before[j.id]) * TICK
            assert 0 < step <= j.max_velocity * 0.05 + TICK, j.name


# -- status, alarms, stop ---------------------------------------------------------------------


@MAPS
def test_status_reports_temperature_load_and_errors(servo_map) -> None:
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        emu.servos[1].write("present_temperature", 57)
        emu.servos[1]._temp = 57.0  # keep the thermal model from pulling it back at once
        emu.servos[2].external_load = 0.25
        arm.clock.sleep(0.03)
        st = arm.status()
        by_id = {s.servo_id: s for s in st.servos}
        assert st.torque_enabled and not st.faulted
        assert [s.servo_id for s in st.servos] == [s.id for s in servo_map.servos]
        assert by_id[1].temperature_c == pytest.approx(57, abs=1)
        # Shoulder has direction -1: load is reported in the joint's sense.
        assert by_id[2].load == pytest.approx(-0.25, abs=0.01)
        assert all(s.errors == () for s in st.servos)


@MAPS
def test_overload_alarm_stops_the_arm(servo_map) -> None:
    q = q_target(servo_map)
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        arm.move_to(q * 0.2, tol=0.01)
        emu.servos[3].inject_alarm("overload")
        with pytest.raises(ServoAlarm) as ei:
            for _ in range(50):
                arm.command_positions(q)
        assert ei.value.alarms == {3: ("overload",)}
        assert "servo 3 (elbow): overload" in str(ei.value)
        # on_stop = "hold": every servo's goal is where it stood, nothing keeps moving.
        held = ticks(emu, "goal_position")
        arm.clock.sleep(0.05)
        assert ticks(emu) == held
        assert emu.servos[3].read("torque_enable") == 0  # the servo's own shutdown
        assert all(
            emu.servos[s.id].read("torque_enable") == 1 for s in servo_map.servos if s.id != 3
        )
        # The arm stays stopped: commands are refused, status still reports the alarm.
        with pytest.raises(ServoAlarm):
            arm.command_positions(q)
        assert ticks(emu, "goal_position") == held
        st = arm.status()
        assert st.faulted and "overload" in st.servos[2].errors
        with pytest.raises(ServoAlarm):
            arm.enable()  # still alarmed: no torque


def test_alarm_with_on_stop_disable_drops_torque() -> None:
    servo_map = replace(ARM5, on_stop="disable")
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        emu.servos[5].inject_alarm("electrical_shock")
        with pytest.raises(ServoAlarm, match=r"servo 5 \(wrist_roll\): electrical_shock"):
            arm.command_positions(arm.commanded)
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())


@pytest.mark.parametrize("on_stop", ["hold", "disable"])
def test_ctrl_c_stops_as_the_servo_map_says(on_stop: str) -> None:
    servo_map = replace(ARM4, on_stop=on_stop)
    q = np.array([1.5, -1.5, 1.5, 1.5])  # 0.6 s away or more at max_velocity
    clock = SimClock()
    with ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu:
        with (
            pytest.raises(KeyboardInterrupt),
            DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
        ):
            arm.enable()
            for _ in range(5):  # moving when the interrupt comes
                arm.command_positions(q)
            raise KeyboardInterrupt
        torque = {s.read("torque_enable") for s in emu.servos.values()}
        if on_stop == "hold":
            assert torque == {1}
            # Held where it was (goal = present as read at the stop; the servos may settle a
            # few ticks back onto it), so it stops rather than finishing the move.
            arm.clock.sleep(0.05)
            goal, present = ticks(emu, "goal_position"), ticks(emu)
            assert goal == present
            arm.clock.sleep(0.05)
            assert ticks(emu) == present
            target = {j.id: j.rad_to_ticks(v) for j, v in zip(servo_map.joints, q, strict=False)}
            assert all(abs(present[i] - target[i]) > 200 for i in target), "move was not cut short"
        else:
            assert torque == {0}


def test_read_only_session_changes_nothing() -> None:
    """A session that never enabled (``hw status``) leaves torque and goals alone on close."""
    servo_map = replace(ARM4, on_stop="disable")
    with ServoBusEmulator(servo_map, transport=LINK) as emu:
        with DynamixelArm(servo_map, port=emu.port) as arm:
            arm.enable()
            arm.detach()
        goals = ticks(emu, "goal_position")
        with DynamixelArm(servo_map, port=emu.port) as viewer:
            assert viewer.torque_enabled
            viewer.status()
        assert all(s.read("torque_enable") == 1 for s in emu.servos.values())
        assert ticks(emu, "goal_position") == goals


# -- faults on the line -----------------------------------------------------------------------


@MAPS
def test_silent_servo_is_reported_by_id(servo_map) -> None:
    with (
        ServoBusEmulator(servo_map, transport="local") as emu,
        DynamixelArm(servo_map, port=emu.port, retries=2, latency_ms=1.0) as arm,
    ):
        arm.enable()
        arm.command_positions(arm.commanded)
        emu.servos[4].silent = True
        with pytest.raises(ServoBusError) as ei:
            arm.command_positions(arm.commanded)
        e = ei.value
        assert isinstance(e, ArmFault) and e.servo_ids == (4,)
        assert e.instruction == ("BULK_READ" if servo_map is ARM4 else "SYNC_READ")
        assert e.result == TIMEOUT_TEXT
        assert e.retries == 2
        assert str(e).startswith("servo 4 (wrist_pitch): ")
        assert "after 2 retries" in str(e)
        # 3 tries of the cycle's read; the stop (hold) then tried the silent servo again.
        assert arm.stats.timeouts >= 3 and arm.stats.failures >= 1
        # A bus fault stops the arm too, and it stays stopped until enabled again.
        assert arm.faulted is e
        with pytest.raises(ServoBusError):
            arm.command_positions(arm.commanded)
        emu.servos[4].silent = False
        arm.enable()
        arm.command_positions(arm.commanded)
        assert arm.faulted is None


@MAPS
def test_recovers_from_dropped_and_corrupt_packets(servo_map) -> None:
    q = q_target(servo_map)
    clock = SimClock()
    with (
        # In-process: no answer is ever late, so every fault counted is one injected.
        ServoBusEmulator(
            servo_map, drop=0.03, corrupt=0.03, seed=7, clock=clock, transport="local"
        ) as emu,
        DynamixelArm(servo_map, port=emu.port, retries=3, clock=clock, latency_ms=1.0) as arm,
    ):
        arm.enable()
        reached = arm.move_to(q, tol=0.005, timeout=20.0)
        for _ in range(60):
            arm.command_positions(q)
        np.testing.assert_allclose(reached, q, atol=0.005)
        s = arm.stats
        injected = emu.stats["dropped"] + emu.stats["corrupted"]
        assert emu.stats["dropped"] > 0 and emu.stats["corrupted"] > 0
        assert s.failures == 0
        assert s.timeouts > 0 and s.corrupt > 0
        # Every detected fault was retried once; faults in packets the driver had already
        # discarded (after an earlier failure in the same group read) go unseen.
        assert s.retries == s.timeouts + s.corrupt + s.lost_writes
        assert 0.8 * injected <= s.timeouts + s.corrupt <= injected


def test_bus_error_names_servo_instruction_result_and_retries() -> None:
    with ServoBusEmulator(ARM4, corrupt=1.0, seed=3, transport="local") as emu:
        bus = DynamixelBus(emu.port, 1_000_000, 1.0, retries=2, names={2: "shoulder"})
        bus.open()
        try:
            reg = emu.servos[2].table["present_temperature"]
            with pytest.raises(ServoBusError) as ei:
                bus.read(2, reg)
        finally:
            bus.close()
    e = ei.value
    assert e.servo_ids == (2,) and e.retries == 2
    assert e.instruction == "READ present_temperature"
    assert e.result in (CORRUPT_TEXT, TIMEOUT_TEXT)  # a flipped header bit reads as silence
    assert (
        str(e) == f"servo 2 (shoulder): READ present_temperature failed after 2 retries: {e.result}"
    )
    assert bus.stats.corrupt + bus.stats.timeouts == 3
    assert bus.stats.retries == 2 and bus.stats.failures == 1


def test_rejected_write_is_not_retried() -> None:
    """A servo refusing an instruction is a bug or a bad value, not line noise."""
    with ServoBusEmulator(ARM5, transport=LINK) as emu:
        bus = DynamixelBus(emu.port, 1_000_000, 2.0, retries=3)
        bus.open()
        try:
            table = emu.servos[1].table
            bus.write(1, table["torque_enable"], 1)
            with pytest.raises(ServoBusError) as ei:  # EEPROM is locked while torque is on
                bus.write(1, table["return_delay_time"], 0)
        finally:
            bus.close()
    assert ei.value.retries == 0
    assert ei.value.instruction == "WRITE return_delay_time=0"
    assert "Writing or Reading is not available" in ei.value.result
    assert bus.stats.rejected == 1 and bus.stats.retries == 0


# -- the Arm contract (picker.interfaces.Arm) -------------------------------------------------


@MAPS
def test_contract_errors_are_the_typed_ones(servo_map) -> None:
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        assert isinstance(arm, Arm)
        with pytest.raises(ArmNotEnabledError, match="call enable"):
            arm.command_positions(arm.commanded)
        with pytest.raises(ArmNotEnabledError):
            arm.set_gripper(0.0)
        arm.enable()
        far = q_target(servo_map, (1.5, -1.2, 1.5, 1.2, 1.5))
        with pytest.raises(MotionTimeoutError) as ei:
            arm.move_to(far, timeout=0.1)
        e = ei.value
        # 1.5 rad at 8 rad/s^2 from rest: 0.05 rad after the 0.11 s of sim time it waited
        assert e.joint == "waist" and e.target == pytest.approx(1.5) and e.timeout == 0.1
        assert e.position == pytest.approx(0.5 * 8.0 * 0.11**2, abs=0.01)
        assert arm.faulted is None  # a timeout is not a fault: the arm holds and obeys
        arm.disable()
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())
        with pytest.raises(ArmNotEnabledError):
            arm.move_to(far)


@MAPS
def test_is_moving_follows_the_servos_moving_flag(servo_map) -> None:
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        assert not arm.is_moving()
        q = q_target(servo_map)
        arm.command_positions(q)
        clock.sleep(0.02)
        assert arm.is_moving() and emu.servos[1].read("moving") == 1
        reached = arm.move_to(q, tol=TICK)
        np.testing.assert_allclose(reached, q, atol=TICK)
        assert not arm.is_moving()
        assert all(s.read("moving") == 0 for s in emu.servos.values())


@MAPS
def test_gripper_feedback_free_and_on_an_obstacle(servo_map) -> None:
    """Measured opening and squeeze: an empty close runs to closed with no load; a block in
    the way stops the fingers at its width and the load rises to the torque limit."""
    g = servo_map.gripper
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        arm.enable()
        arm.set_gripper(g.max_opening)
        clock.sleep(1.0)
        s = arm.read_gripper()
        assert s.opening == pytest.approx(g.max_opening) and s.goal == pytest.approx(g.max_opening)
        assert abs(s.load) < 0.01 and not s.moving
        arm.set_gripper(0.0)
        clock.sleep(0.05)
        s = arm.read_gripper()
        assert s.moving and 0.0 < s.opening < g.max_opening and s.goal == 0.0
        clock.sleep(1.0)
        s = arm.read_gripper()
        assert s.opening == 0.0 and abs(s.load) < 0.01 and not s.moving
        # A 30 mm block between the fingers: they stop on it and squeeze.
        arm.set_gripper(g.max_opening)
        clock.sleep(1.0)
        block = g.opening_to_ticks(0.03)
        closing = np.sign(g.closed_ticks - g.open_ticks)

        def obstacle(servo_id: int, ticks: float) -> float | None:
            return block if (ticks - block) * closing > 0 else None

        emu.set_obstacle(g.id, obstacle)
        arm.set_gripper(0.0)
        clock.sleep(1.0)
        s = arm.read_gripper()
        assert s.opening == pytest.approx(0.03, abs=1e-4) and s.goal == 0.0
        assert s.load == pytest.approx(1.0, abs=0.01)  # the torque limit: 1023 of 1023
        assert not s.moving  # stalled: its profile has run out
        st = {x.servo_id: x for x in arm.status().servos}
        assert st[g.id].load == pytest.approx(closing * g.direction, abs=0.01)  # horn turns CW
        # Opening again: the fingers leave the block, the squeeze falls away.
        arm.set_gripper(g.max_opening)
        clock.sleep(1.0)
        s = arm.read_gripper()
        assert s.opening == pytest.approx(g.max_opening) and abs(s.load) < 0.01


@MAPS
def test_status_reads_torque_per_servo(servo_map) -> None:
    clock = SimClock()
    with (
        ServoBusEmulator(servo_map, clock=clock, transport=LINK) as emu,
        DynamixelArm(servo_map, port=emu.port, clock=clock, latency_ms=LATENCY_MS) as arm,
    ):
        assert {s.torque_enabled for s in arm.status().servos} == {False}
        arm.enable()
        emu.servos[3].write("torque_enable", 0)  # e.g. its own shutdown
        by_id = {s.servo_id: s.torque_enabled for s in arm.status().servos}
        assert by_id == {s.id: s.id != 3 for s in servo_map.servos}
