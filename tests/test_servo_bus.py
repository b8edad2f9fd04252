"""Emulated servo bus: motion model, protocol corner cases, noise, lifecycle and the CLI.

Byte-level exchanges go over a real pseudo-terminal with pyserial; the motion model is
stepped directly with explicit ``dt`` so its numbers are exact. The tests that need the
pty's real-time behaviour (its idle-line timeout, a stalled reader, the CLI subprocess) are
marked ``realtime``; none asserts on how long anything took.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import dynamixel_sdk as sdk
import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from picker.clock import SimClock
from picker.dynamixel import packets as pk
from picker.dynamixel.servo_map import load_servo_map
from picker.paths import data_path
from picker.sim.servo_bus import (
    AMBIENT_C,
    NO_LOAD_RPM,
    EmulatedServo,
    ServoBusEmulator,
    ServoBusEmulatorError,
    emulator_from_servo_map,
)

ROOT = Path(__file__).parents[1]
TICKS_PER_S_PER_RPM = 4096 / 60


pytestmark = pytest.mark.usefixtures("sdk_latency_allowance")


def transact(ser: serial.Serial, data: bytes, want: int, timeout: float = 0.5) -> bytes:
    """Write ``data``; return what comes back once ``want`` bytes arrived (or on timeout)."""
    ser.reset_input_buffer()
    ser.write(data)
    out = bytearray()
    deadline = time.monotonic() + timeout
    while len(out) < want and time.monotonic() < deadline:
        out += ser.read(want - len(out))
    return bytes(out)


def quiet(ser: serial.Serial, for_s: float = 0.03) -> bytes:
    """Read until the line has been silent for ``for_s``."""
    out = bytearray()
    last = time.monotonic()
    while time.monotonic() - last < for_s:
        chunk = ser.read(256)
        if chunk:
            out += chunk
            last = time.monotonic()
    return bytes(out)


@pytest.fixture
def p2_bus() -> Iterator[tuple[ServoBusEmulator, serial.Serial]]:
    bus = ServoBusEmulator([EmulatedServo(1, "MX-28(2.0)"), EmulatedServo(2, "MX-28(2.0)")]).start()
    with serial.Serial(bus.port, 1_000_000, timeout=0.005) as ser:
        yield bus, ser
    bus.stop()


# ---------------------------------------------------------------------------- motion model


def test_p2_follows_goal_at_profile_velocity() -> None:
    s = EmulatedServo(1, "MX-28(2.0)", registers={"profile_velocity": 100})
    s.write("torque_enable", 1)
    s.write("goal_position", 2048 + 1000)
    for _ in range(10):
        s.step(0.01)
    rate = 100 * 0.229 * TICKS_PER_S_PER_RPM  # 1563 ticks/s
    assert s.read("present_position") == round(2048 + rate * 0.1)
    assert s.read("present_velocity") == 100
    assert s.read("moving") == 1 and s.read("moving_status") & 0x02
    assert s.read("present_load") > 0  # friction while moving CCW (+)
    for _ in range(100):
        s.step(0.01)
    assert s.read("present_position") == 3048
    assert (s.read("moving"), s.read("present_velocity"), s.read("moving_status") & 1) == (0, 0, 1)


def test_p1_moving_speed_and_zero_means_no_load_speed() -> None:
    s = EmulatedServo(1, "MX-28", registers={"moving_speed": 200})
    s.write("torque_enable", 1)
    s.write("goal_position", 100)  # CW: present speed and load carry bit 10
    s.step(0.1)
    rate = 200 * 0.114 * TICKS_PER_S_PER_RPM
    assert s.read("present_position") == round(2048 - rate * 0.1)
    speed = s.read("present_speed")
    assert speed & 1024 and (speed & 1023) * 0.11 == pytest.approx(200 * 0.114, rel=0.01)
    assert s.read("present_load") & 1024
    s.write("moving_speed", 0)
    s.step(0.1)
    assert (s.read("present_speed") & 1023) * 0.11 == pytest.approx(NO_LOAD_RPM, rel=0.01)
    s.write("moving_speed", 1023)  # 116 rpm asked; the motor cannot
    assert s.speed_limit() == pytest.approx(NO_LOAD_RPM * TICKS_PER_S_PER_RPM)


def test_torque_off_holds_nothing_and_goal_is_kept() -> None:
    s = EmulatedServo(1, "MX-28(2.0)")
    s.write("goal_position", 3000)
    s.step(0.5)
    assert s.read("present_position") == 2048 and s.read("moving") == 0
    # Torque on later: the stale goal is followed (the jump a safe start must avoid).
    s.write("torque_enable", 1)
    s.step(0.05)
    assert s.read("present_position") > 2048


def test_heating_under_load_trips_overheating_shutdown() -> None:
    s = EmulatedServo(1, "MX-28(2.0)", registers={"temperature_limit": 60})
    s.write("torque_enable", 1)
    s.external_load = 1.0
    for _ in range(60):
        s.step(1.0)
    t1 = s.read("present_temperature")
    assert AMBIENT_C < t1 < 60
    for _ in range(600):
        s.step(1.0)
    assert "overheating" in s.alarms
    assert s.read("hardware_error_status") == 0x04 and s.read("torque_enable") == 0
    assert s.status_error() == 0x80


def test_obstacle_stalls_the_horn_and_its_load_rises_to_the_torque_limit() -> None:
    """Fingers closing on a block: the horn stops where it is blocked, the position error
    grows as the profile runs on, and present load saturates at the torque limit (CW: bit
    10); the servo warms slowly with |load|; free again, it moves on and the load falls."""
    s = EmulatedServo(5, "MX-28", registers={"moving_speed": 200})
    s.write("torque_enable", 1)
    s.obstacle = lambda sid, ticks: 1800.0 if sid == 5 and ticks < 1800 else None
    s.write("goal_position", 1500)  # CW, past the obstacle
    loads = []
    for _ in range(100):
        s.step(0.01)
        loads.append(s.read("present_load"))
    assert s.read("present_position") == 1800
    assert all(raw & 1024 for raw in loads[-50:])  # pushing clockwise
    magnitudes = [raw & 1023 for raw in loads]
    assert magnitudes == sorted(magnitudes)  # rises as the error grows, then holds
    assert magnitudes[-1] == 1000  # 100 %: the torque limit (1023, the factory value, caps it)
    assert s.read("moving") == 0 and s.read("present_speed") == 0  # stalled, profile done
    t0 = s.read("present_temperature")
    for _ in range(60):
        s.step(1.0)
    # first order towards ambient + 45 degC at full load, tau 120 s: +17.7 after 60 s
    assert s.read("present_temperature") == pytest.approx(
        AMBIENT_C + 45 * (1 - math.exp(-0.5)), abs=1
    )
    assert t0 < 32
    s.obstacle = None
    for _ in range(100):
        s.step(0.01)
    assert s.read("present_position") == 1500 and (s.read("present_load") & 1023) == 0


def test_acceleration_limit_gives_a_trapezoid() -> None:
    """Profile acceleration (P2) shapes the start of a move: 0.5 a t^2, then the profile
    velocity; 0 (the factory value) means constant speed from the first step."""
    s = EmulatedServo(
        1, "MX-28(2.0)", registers={"profile_velocity": 100, "profile_acceleration": 20}
    )
    s.write("torque_enable", 1)
    s.write("goal_position", 2048 + 3000)
    a = 20 * 214.577 * TICKS_PER_S_PER_RPM / 60  # ticks/s^2
    for _ in range(10):
        s.step(0.01)
    assert s.read("present_position") - 2048 == pytest.approx(0.5 * a * 0.1**2, rel=0.15)
    for _ in range(90):
        s.step(0.01)
    assert s.read("present_velocity") == 100  # cruising at the profile velocity
    for _ in range(300):
        s.step(0.01)
    assert s.read("present_position") == 5048 and s.read("moving") == 0


def test_x_series_reports_current() -> None:
    s = EmulatedServo(1, "XM430-W350")
    s.write("torque_enable", 1)
    s.external_load = -0.5
    s.step(0.01)
    assert s.read("present_current") == round(-0.5 * 1193)


def test_servo_map_zero_offsets_and_on_step() -> None:
    clock = SimClock()
    bus = emulator_from_servo_map(data_path("hardware", "arm5.toml"), clock=clock)
    try:
        smap = load_servo_map(data_path("hardware", "arm5.toml"))
        assert bus.protocol == 2.0 and sorted(bus.servos) == [s.id for s in smap.servos]
        assert {i: s.read("present_position") for i, s in bus.servos.items()} == {
            s.id: s.zero_offset_ticks for s in smap.servos
        }
        seen: list[dict[int, int]] = []
        bus.on_step = seen.append
        bus.servos[2].write("torque_enable", 1)
        bus.servos[2].write("goal_position", 2148)
        bus.step(0.01)
        assert seen and seen[-1][2] > 2048 and seen[-1][1] == 2048
    finally:
        bus.stop()
    other = ServoBusEmulator(
        load_servo_map(data_path("hardware", "arm4.toml")), initial_ticks={3: 1000}
    )
    try:
        assert other.servos[3].read("present_position") == 1000
        assert other.servos[3].read("goal_position") == 1000
    finally:
        other.stop()


def test_bad_configurations_are_refused() -> None:
    with pytest.raises(ServoBusEmulatorError, match="one protocol"):
        ServoBusEmulator([EmulatedServo(1, "MX-28"), EmulatedServo(2, "MX-28(2.0)")])
    with pytest.raises(ServoBusEmulatorError, match="duplicate"):
        ServoBusEmulator([EmulatedServo(1, "MX-28"), EmulatedServo(1, "MX-28")])
    with pytest.raises(ServoBusEmulatorError, match="drop"):
        ServoBusEmulator([EmulatedServo(1, "MX-28")], drop=1.5)
    with pytest.raises(ValueError, match="encoder"):
        EmulatedServo(1, "MX-28").inject_alarm("encoder")  # a P2-only alarm


# ---------------------------------------------------------------------------- protocol details


def test_p2_partial_register_write_and_out_of_table_read(p2_bus) -> None:
    bus, ser = p2_bus
    # 2 bytes into the 4-byte goal position: Data Length Error, nothing written.
    raw = pk.instruction_packet(2.0, 1, pk.WRITE, bytes([116, 0, 0x10, 0x00]))
    (st_pkt,) = pk.parse_all(2.0, transact(ser, raw, 11))
    assert pk.status_fields(st_pkt) == (1, 0x05, b"")
    assert bus.servos[1].read("goal_position") == 2048
    # Past the end of the table: Access Error.
    raw = pk.instruction_packet(2.0, 1, pk.READ, bytes([0x90, 0x00, 0x10, 0x00]))
    (st_pkt,) = pk.parse_all(2.0, transact(ser, raw, 11))
    assert pk.status_fields(st_pkt) == (1, 0x07, b"")


def test_action_without_reg_write_is_instruction_error(p2_bus) -> None:
    _, ser = p2_bus
    (st_pkt,) = pk.parse_all(2.0, transact(ser, pk.instruction_packet(2.0, 2, pk.ACTION), 11))
    assert pk.status_fields(st_pkt) == (2, 0x02, b"")
    bus = ServoBusEmulator([EmulatedServo(1, "MX-28")]).start()
    try:
        with serial.Serial(bus.port, 1_000_000, timeout=0.005) as ser1:
            (st1,) = pk.parse_all(1.0, transact(ser1, pk.instruction_packet(1.0, 1, pk.ACTION), 6))
            assert pk.status_fields(st1) == (1, 0x40, b"")  # P1 bit 6: instruction error
            unknown = pk.instruction_packet(1.0, 1, 0x55)
            (st1,) = pk.parse_all(1.0, transact(ser1, unknown, 6))
            assert pk.status_fields(st1) == (1, 0x40, b"")
    finally:
        bus.stop()


def test_byte_stuffing_both_directions_with_sdk(p2_bus) -> None:
    bus, _ = p2_bus
    port = sdk.PortHandler(bus.port)
    assert port.openPort()
    ph = sdk.PacketHandler(2.0)
    try:
        value = 0x00FDFFFF  # little-endian FF FF FD 00: a header inside the data
        assert ph.write4ByteTxRx(port, 1, 20, value) == (sdk.COMM_SUCCESS, 0)  # homing offset
        assert bus.servos[1].read("homing_offset") == value
        assert ph.read4ByteTxRx(port, 1, 20) == (value, sdk.COMM_SUCCESS, 0)
    finally:
        port.closePort()
    # And the emulator's status packet carries the stuffing byte on the wire.
    with serial.Serial(bus.port, 1_000_000, timeout=0.005) as ser:
        raw = transact(ser, pk.instruction_packet(2.0, 1, pk.READ, bytes([20, 0, 4, 0])), 16)
    assert bytes.fromhex("FF FF FD FD 00") in raw[7:]
    (st_pkt,) = pk.parse_all(2.0, raw)
    assert pk.status_fields(st_pkt)[2] == value.to_bytes(4, "little")


def test_noise_and_the_other_protocol_are_skipped(p2_bus) -> None:
    bus, ser = p2_bus
    ping = pk.instruction_packet(2.0, 1, pk.PING)
    answer = pk.status_packet(2.0, 1, 0, bytes([30, 0, 41]))
    p1_ping = pk.instruction_packet(1.0, 1, pk.PING)
    noise = bytes([0xFF, 0xFF, 0xFD, 0x00, 0x01, 0xFF, 0x03]) + os.urandom(64) + p1_ping
    assert transact(ser, noise + ping, len(answer)) + quiet(ser) == answer
    assert quiet(ser) == b""
    assert transact(ser, p1_ping, 1, timeout=0.1) == b""  # a P1 packet is noise to a P2 bus
    assert bus.stats["garbage_bytes"] >= 64 and bus.stats["answered"] == 1


@pytest.mark.realtime  # the pty's buffer filling up while nobody reads
def test_unanswered_statuses_do_not_stall_stop() -> None:
    bus = ServoBusEmulator([EmulatedServo(1, "MX-28(2.0)", registers={"return_delay_time": 0})])
    bus.start()
    with serial.Serial(bus.port, 1_000_000, timeout=0) as ser:
        ping = pk.instruction_packet(2.0, 1, pk.PING)
        for _ in range(40):  # ~20 kB of answers that nobody reads: the pty fills up
            ser.write(ping * 100)
        deadline = time.monotonic() + 5.0
        while bus.stats["tx_overflow"] == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        bus.stop()  # returns (a stalled thread would be left alive: join times out)
        assert not bus.serving
    assert bus.stats["tx_overflow"] > 0 and bus.stats["internal_errors"] == 0


def test_link_symlink_made_and_removed(tmp_path: Path) -> None:
    link = tmp_path / "ttyDXL"
    with ServoBusEmulator([EmulatedServo(1, "MX-28")], link=link) as bus:
        assert link.is_symlink() and os.readlink(link) == bus.port
        with serial.Serial(str(link), 1_000_000, timeout=0.005) as ser:
            assert transact(ser, pk.instruction_packet(1.0, 1, pk.PING), 6) == bytes.fromhex(
                "FF FF 01 02 00 FC"
            )
    assert not link.exists() and not link.is_symlink()
    link.write_text("not a link")
    with pytest.raises(ServoBusEmulatorError, match="not a symlink"):
        ServoBusEmulator([EmulatedServo(1, "MX-28")], link=link).start()


# ---------------------------------------------------------------------------- property test


@pytest.fixture(scope="module")
def buses() -> Iterator[dict[float, tuple[ServoBusEmulator, serial.Serial]]]:
    out = {}
    for protocol, model in ((1.0, "MX-28"), (2.0, "MX-28(2.0)")):
        bus = ServoBusEmulator([EmulatedServo(1, model, registers={"return_delay_time": 0})])
        out[protocol] = (bus.start(), serial.Serial(bus.port, 1_000_000, timeout=0.002))
    yield out
    for bus, ser in out.values():
        ser.close()
        bus.stop()


_noise = st.lists(
    st.one_of(st.sampled_from([0xFF, 0xFD, 0x00, 0x01, 0xFE, 0x02]), st.integers(0, 255)),
    max_size=120,
).map(bytes)


@pytest.mark.realtime  # recovery from a swallowing header is the idle-line timeout
@settings(
    max_examples=40,
    deadline=3000,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    garbage=_noise,
    protocol=st.sampled_from([1.0, 2.0]),
    cut=st.integers(0, 12),
    long_header=st.booleans(),
)
def test_random_and_truncated_streams_over_the_pty(
    buses, garbage: bytes, protocol: float, cut: int, long_header: bool
) -> None:
    bus, ser = buses[protocol]
    addr = bytes([36, 2]) if protocol == 1.0 else bytes([132, 0, 4, 0])
    valid = pk.instruction_packet(protocol, 1, pk.READ, addr)
    # A header claiming a long packet swallows what follows: only the servo's idle-line
    # timeout (and rescanning behind that header) recovers the valid packet.
    claim = bytes.fromhex("FF FF 01 C8" if protocol == 1.0 else "FF FF FD 00 01 00 02")
    stream = garbage + (claim if long_header else b"") + valid[:cut] + valid
    n = 2 if protocol == 1.0 else 4
    expected = pk.status_packet(protocol, 1, 0, (2048).to_bytes(n, "little"))
    quiet(ser)  # start from an idle line
    ser.write(stream)
    got = bytearray()
    deadline = time.monotonic() + 0.5
    while expected not in got and time.monotonic() < deadline:
        got += ser.read(64)
    assert bus.serving
    assert bus.stats["internal_errors"] == 0
    # What the servo must have seen: the valid READ, unless noise formed a checksum-valid
    # packet overlapping it (then the servo rightly took that one).
    seen = pk.parse_all(protocol, stream)
    start = len(stream) - len(valid)
    if any(p.start == start and p.raw == valid for p in seen):
        assert expected in got, f"no answer after {stream.hex(' ')}; got {bytes(got).hex(' ')}"
    else:
        assert any(p.start < start < p.end for p in seen)
    # Still answering afterwards.
    quiet(ser)
    ping = pk.instruction_packet(protocol, 1, pk.PING)
    assert transact(ser, ping, 6 if protocol == 1.0 else 14)


# ---------------------------------------------------------------------------- CLI


@pytest.mark.realtime  # a subprocess serving a pty until SIGINT
def test_cli_serves_until_interrupted_and_prints_stats(tmp_path: Path) -> None:
    link = tmp_path / "dxl"
    cmd = [
        sys.executable, "-m", "picker", "sim", "servo-bus",
        "--servo-map", str(ROOT / "hardware" / "arm5.toml"), "--link", str(link),
        "--silent", "6", "--return-delay", "0",
    ]  # fmt: skip
    # a launcher without job control (a background `bash -c`) leaves SIGINT ignored in
    # its children; the emulator must see Ctrl-C as a terminal would send it
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        port_path = proc.stdout.readline().strip()
        assert port_path.startswith("/dev/pts/") and os.readlink(link) == port_path
        port = sdk.PortHandler(str(link))
        assert port.openPort()
        ph = sdk.PacketHandler(2.0)
        assert ph.ping(port, 1) == (30, sdk.COMM_SUCCESS, 0)
        assert ph.ping(port, 6)[1] == sdk.COMM_RX_TIMEOUT
        assert ph.read1ByteTxRx(port, 1, 9) == (0, sdk.COMM_SUCCESS, 0)  # --return-delay 0
        port.closePort()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)  # the serving thread is joined (up to 5 s)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["packets_in"] == 3 and stats["answered"] == 2 and stats["ignored"] == 1
    assert "IDs [1, 2, 3, 4, 5, 6]" in err
    assert not link.is_symlink()


def test_cli_rejects_bad_alarm() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "picker", "sim", "servo-bus", "--alarm", "2:encoder:1"],
        capture_output=True, text=True, cwd=ROOT, timeout=30,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "servo 2: no alarm 'encoder' on protocol 1.0" in proc.stderr


# -- the package's own API --------------------------------------------------------------------

_DRIVER_AND_BUS = ("picker/hardware", "picker/sim/servo_bus", "picker/dynamixel")


def test_no_private_attribute_is_read_across_objects() -> None:
    """The dispatch, the driver and the protocol code use each other's public methods only
    (``servo._get`` in the dispatch was the last private read)."""
    import ast

    found = []
    for folder in _DRIVER_AND_BUS:
        for p in sorted((ROOT / folder).glob("*.py")):
            for n in ast.walk(ast.parse(p.read_text())):
                private = isinstance(n, ast.Attribute) and n.attr.startswith("_")
                if private and not n.attr.startswith("__"):
                    own = isinstance(n.value, ast.Name) and n.value.id in ("self", "cls")
                    if not own:
                        found.append(f"{p.relative_to(ROOT)}:{n.lineno} {ast.unparse(n)}")
    assert not found, "\n".join(found)


def test_register_value_reads_by_name_with_a_default() -> None:
    servo = EmulatedServo(3, "MX-28", registers={"return_delay_time": 7})
    assert servo.register_value("return_delay_time") == 7
    assert servo.register_value("id") == 3
    assert servo.register_value("profile_velocity", 99) == 99  # a P2 register: not on P1


def test_driver_and_bus_modules_and_functions_stay_small() -> None:
    """Modules of at most 400 lines, functions of at most 80 (the review's limits), here for the
    driver, the emulated bus and its bench (``ServoBusEmulator.__init__`` had 91 lines,
    ``run_bus_bench`` 88, ``hardware/bus.py`` 511 and ``hardware/arm.py`` 447)."""
    import ast

    files = [p for folder in _DRIVER_AND_BUS for p in sorted((ROOT / folder).glob("*.py"))]
    files += [ROOT / "picker" / "bench" / "bus.py", ROOT / "picker" / "sim" / "arm.py"]
    long = []
    for p in files:
        text = p.read_text()
        if len(text.splitlines()) > 400:
            long.append(f"{p.relative_to(ROOT)}: {len(text.splitlines())} lines")
        for n in ast.walk(ast.parse(text)):
            if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef):
                size = n.end_lineno - n.lineno + 1
                if size > 80:
                    long.append(f"{p.relative_to(ROOT)}:{n.lineno} {n.name}: {size} lines")
    assert not long, "\n".join(long)
