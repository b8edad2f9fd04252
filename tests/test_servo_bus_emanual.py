"""The emulated bus answers every e-Manual example instruction with the e-Manual's bytes.

Each example runs on a fresh emulator configured as the entry's ``cond`` says, on its
in-process ``emu://`` port opened with pyserial (the bytes are the pty's, without its thread
scheduling): the instruction bytes go in, and the bytes that come back must equal the
e-Manual's status packets exactly (none for broadcast writes).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import serial

from picker.sim.servo_bus import EmulatedServo, ServoBusEmulator


def exchange(ser: serial.Serial, data: bytes, expect: int, quiet_s: float = 0.05) -> bytes:
    """Write ``data``; read until ``expect`` bytes came, then ``quiet_s`` more of silence."""
    ser.reset_input_buffer()
    ser.write(data)
    out = bytearray()
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        chunk = ser.read(max(1, expect - len(out)))
        out += chunk
        if len(out) >= expect and not chunk:
            break
        if len(out) >= expect:
            ser.timeout = quiet_s  # anything extra would show within this time
    return bytes(out)


def run_entry(
    servos: list[EmulatedServo], entry: dict, before: Callable[[serial.Serial], None] | None = None
) -> tuple[ServoBusEmulator, list[str]]:
    """Send one example's instruction to fresh servos; return the bus and status hex strings."""
    bus = ServoBusEmulator(servos, transport="local").start()
    try:
        with serial.serial_for_url(bus.port, 1_000_000, timeout=0.05) as ser:
            if before:
                before(ser)
            expected = b"".join(bytes.fromhex(s) for s in entry["status"])
            got = exchange(ser, bytes.fromhex(entry["inst"]), len(expected))
    finally:
        bus.stop()
    # Split what came back at the e-Manual's packet boundaries, for a readable failure.
    parts, i = [], 0
    for s in entry["status"]:
        n = len(bytes.fromhex(s))
        parts.append(got[i : i + n].hex(" ").upper())
        i += n
    if i < len(got):
        parts.append("EXTRA " + got[i:].hex(" ").upper())
    return bus, parts


def xm(sid: int, **registers: int) -> EmulatedServo:
    # e-Manual Protocol 2.0 examples: XM430-W210, model number 1030 (0x0406), firmware 38.
    return EmulatedServo(sid, "XM430-W210", firmware=38, registers=registers)


def mx(sid: int, **registers: int) -> EmulatedServo:
    return EmulatedServo(sid, "MX-28", registers=registers)


# ---------------------------------------------------------------------------- Protocol 2.0


def test_p2_examples_are_all_covered(emanual: dict) -> None:
    covered = {n.removeprefix("test_p2_") for n in globals() if n.startswith("test_p2_")}
    assert set(emanual["protocol2"]) <= covered


def test_p2_ping_id1(emanual: dict) -> None:
    e = emanual["protocol2"]["ping_id1"]
    _, got = run_entry([xm(1)], e)
    assert got == e["status"]


def test_p2_ping_broadcast(emanual: dict) -> None:
    e = emanual["protocol2"]["ping_broadcast"]
    _, got = run_entry([xm(2), xm(1)], e)  # answers come in ID order
    assert got == e["status"]


def test_p2_read_present_position(emanual: dict) -> None:
    e = emanual["protocol2"]["read_present_position"]
    _, got = run_entry([xm(1, present_position=166)], e)
    assert got == e["status"]


def test_p2_write_goal_position(emanual: dict) -> None:
    e = emanual["protocol2"]["write_goal_position"]
    s = xm(1)
    _, got = run_entry([s], e)
    assert got == e["status"]
    assert s.read("goal_position") == 512


def test_p2_reg_write_goal_velocity(emanual: dict) -> None:
    e = emanual["protocol2"]["reg_write_goal_velocity"]
    s = xm(1)
    _, got = run_entry([s], e)
    assert got == e["status"]
    assert s.read("registered_instruction") == 1
    assert s.read("goal_velocity") == 0  # registered, not yet applied


def test_p2_action(emanual: dict) -> None:
    # ACTION needs a registered write (else Instruction Error): send the e-Manual's first.
    reg = bytes.fromhex(emanual["protocol2"]["reg_write_goal_velocity"]["inst"])
    e = emanual["protocol2"]["action"]
    s = xm(1)
    _, got = run_entry([s], e, before=lambda ser: exchange(ser, reg, 11))
    assert got == e["status"]
    assert s.read("goal_velocity") == 200
    assert s.read("registered_instruction") == 0


def test_p2_factory_reset_except_id(emanual: dict) -> None:
    e = emanual["protocol2"]["factory_reset_except_id"]
    s = EmulatedServo(1, "XM430-W210", firmware=38, registers={"return_delay_time": 0})
    _, got = run_entry([s], e)
    assert got == e["status"]
    assert s.read("return_delay_time") == 250 and s.id == 1


def test_p2_reboot(emanual: dict) -> None:
    e = emanual["protocol2"]["reboot"]
    s = xm(1, torque_enable=1, led=1)
    _, got = run_entry([s], e)
    assert got == e["status"]
    assert s.read("torque_enable") == 0 and s.read("led") == 0


def test_p2_clear_multiturn(emanual: dict) -> None:
    e = emanual["protocol2"]["clear_multiturn"]
    s = xm(1, present_position=4096 * 2 + 100)
    _, got = run_entry([s], e)
    assert got == e["status"]
    assert s.read("present_position") == 100


def test_p2_sync_read_present_position(emanual: dict) -> None:
    e = emanual["protocol2"]["sync_read_present_position"]
    _, got = run_entry([xm(1, present_position=166), xm(2, present_position=2079)], e)
    assert got == e["status"]


def test_p2_sync_write_goal_position(emanual: dict) -> None:
    e = emanual["protocol2"]["sync_write_goal_position"]
    s1, s2 = xm(1), xm(2)
    _, got = run_entry([s1, s2], e)
    assert got == []
    assert (s1.read("goal_position"), s2.read("goal_position")) == (150, 170)


def test_p2_bulk_read(emanual: dict) -> None:
    e = emanual["protocol2"]["bulk_read"]
    servos = [xm(1, present_input_voltage=119), xm(2, present_temperature=36)]
    _, got = run_entry(servos, e)
    assert got == e["status"]


def test_p2_bulk_write(emanual: dict) -> None:
    e = emanual["protocol2"]["bulk_write"]
    s1, s2 = xm(1, max_voltage_limit=140), xm(2, temperature_limit=70)
    _, got = run_entry([s1, s2], e)
    assert got == []
    assert s1.read("max_voltage_limit") == 160 and s2.read("temperature_limit") == 80


# ---------------------------------------------------------------------------- Protocol 1.0


def test_p1_examples_are_all_covered(emanual: dict) -> None:
    covered = {n.removeprefix("test_p1_") for n in globals() if n.startswith("test_p1_")}
    assert set(emanual["protocol1"]) <= covered


def test_p1_checksum_example(emanual: dict) -> None:
    # The e-Manual prints this WRITE only to show the checksum, with no status packet; a
    # servo at status return level 2 answers it as it answers any error-free instruction.
    e = dict(emanual["protocol1"]["checksum_example"])
    e["status"] = emanual["protocol1"]["ping_id1"]["status"]
    s = mx(1)
    _, got = run_entry([s], e)
    assert got == e["status"]
    assert (s.read("min_voltage_limit"), s.read("max_voltage_limit")) == (0x64, 0xAA)


def test_p1_error_example(emanual: dict) -> None:
    # No instruction in the e-Manual: the status of a servo in overload and overheating.
    e = dict(emanual["protocol1"]["error_example"])
    e["inst"] = emanual["protocol1"]["ping_id1"]["inst"]
    s = mx(1)
    s.inject_alarm("overload")
    s.inject_alarm("overheating")
    _, got = run_entry([s], e)
    assert got == e["status"]


def test_p1_ping_id1(emanual: dict) -> None:
    e = emanual["protocol1"]["ping_id1"]
    _, got = run_entry([mx(1)], e)
    assert got == e["status"]


def test_p1_read_present_temperature(emanual: dict) -> None:
    e = emanual["protocol1"]["read_present_temperature"]
    _, got = run_entry([mx(1, present_temperature=32)], e)
    assert got == e["status"]


def test_p1_write_id_broadcast(emanual: dict) -> None:
    e = emanual["protocol1"]["write_id_broadcast"]
    s = mx(5)
    bus, got = run_entry([s], e)
    assert got == []
    assert s.id == 1 and list(bus.servos) == [1]


def test_p1_reg_write_goal_position(emanual: dict) -> None:
    e = emanual["protocol1"]["reg_write_goal_position"]
    s = mx(1)
    _, got = run_entry([s], e)
    assert got == e["status"]
    assert s.read("registered") == 1 and s.read("goal_position") == 2048


def test_p1_action_broadcast(emanual: dict) -> None:
    reg = bytes.fromhex(emanual["protocol1"]["reg_write_goal_position"]["inst"])
    e = emanual["protocol1"]["action_broadcast"]
    s = mx(1)
    _, got = run_entry([s], e, before=lambda ser: exchange(ser, reg, 6))
    assert got == []
    assert s.read("goal_position") == 500 and s.read("registered") == 0


def test_p1_factory_reset_id0(emanual: dict) -> None:
    e = emanual["protocol1"]["factory_reset_id0"]
    s = mx(0, return_delay_time=0)
    _, got = run_entry([s], e)
    assert got == e["status"]  # answered from ID 0, then reset: Protocol 1.0 resets the ID too
    assert s.id == 1 and s.read("return_delay_time") == 250


def test_p1_sync_write_pos_speed(emanual: dict) -> None:
    e = emanual["protocol1"]["sync_write_pos_speed"]
    s0, s1 = mx(0), mx(1)
    _, got = run_entry([s0, s1], e)
    assert got == []
    assert (s0.read("goal_position"), s0.read("moving_speed")) == (0x010, 0x150)
    assert (s1.read("goal_position"), s1.read("moving_speed")) == (0x220, 0x360)


def test_p1_bulk_read(emanual: dict) -> None:
    e = emanual["protocol1"]["bulk_read"]
    # Both answers carry 0x8000: ID 1's goal position and ID 2's present position.
    s1, s2 = mx(1, goal_position=0x8000), mx(2, present_position=0x8000)
    _, got = run_entry([s1, s2], e)
    assert got == e["status"]
