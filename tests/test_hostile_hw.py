"""Hostile servo maps, options and devices for the arm tools (issue 11): a lost port, a
loopback, a second emulator, a wrong protocol, a typo in ``calibrate joints``; each a clear
error, and nothing on the arm changed that should not be."""

from __future__ import annotations

import math
import os
import select
import subprocess
import sys
import threading
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest

from picker.calibration.joints import (
    CalibrationError,
    JointCalibration,
    calibrate_joints,
    write_calibration,
)
from picker.cli import main
from picker.cli.hw import format_status
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import PickerError
from picker.hardware import DynamixelArm
from picker.hardware.errors import EchoingPortError, PortLostError, ServoSetupError
from picker.hardware.scan import scan_bus
from picker.interfaces import ArmStatus, ServoStatus
from picker.paths import data_path
from picker.sim.servo_bus import ServoBusEmulator

ARM4_PATH = data_path("hardware", "arm4.toml")
ARM4 = load_servo_map(ARM4_PATH)
ARM5 = load_servo_map(data_path("hardware", "arm5.toml"))


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as e:
        code = int(e.code or 0)
    return code, capsys.readouterr().err


# -- servo maps ------------------------------------------------------------------------------

_ARM4 = ARM4_PATH.read_text()
_NO_JOINTS = _ARM4[: _ARM4.index("[[joint]]")] + _ARM4[_ARM4.index("[gripper]") :]

# (old, new, key named, fragment naming the value or the fix)
SERVO_MAPS = [
    (
        "max_acceleration = 8.0",
        "max_acceleration = 38.4",
        "joint[0][waist].max_acceleration",
        "255 counts",
    ),
    ('on_stop = "hold"', 'onstop = "disable"', "arm.onstop", "did you mean 'on_stop'"),
    (
        "max_velocity = 2.0",
        "max_velocty = 20",
        "joint[0][waist].max_velocty",
        "did you mean 'max_velocity'",
    ),
    ("max_velocity = 2.0", "max_velocity = nan", "joint[0][waist].max_velocity", "nan"),
    ("max_velocity = 2.0", "max_velocity = inf", "joint[0][waist].max_velocity", "inf"),
    ("max_opening = 0.05", "max_opening = 0", "gripper.max_opening", "got 0"),
    ("max_opening = 0.05", "max_opening = -0.05", "gripper.max_opening", "got -0.05"),
    ("max_opening = 0.05", "max_opening = nan", "gripper.max_opening", "nan"),
    (_ARM4, "joint = [1, 2]\n" + _NO_JOINTS, "joint", "[[joint]]"),
    ("limits_rad = [-2.6, 2.6]", "limits_rad = [-2.6, nan]", "joint[0][waist].limits_rad", "nan"),
    ("id = 1\n", "id = 300\n", "joint[0][waist].id", "got 300"),
    ("direction = 1\n", "direction = 1.0\n", "joint[0][waist].direction", "got 1.0"),
    # 4 Mbps is an MX-28's on Protocol 2.0 only (Protocol 1.0 tops out at 3 Mbps)
    ("baud = 1000000", "baud = 4000000", "joint[0][waist].baud", "on protocol 1.0"),
]


@pytest.mark.parametrize(
    ("old", "new", "key", "fragment"), SERVO_MAPS, ids=[c[2] + ":" + c[1][:20] for c in SERVO_MAPS]
)
def test_hostile_servo_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, key: str, fragment: str
) -> None:
    text = _ARM4
    assert old in text
    path = tmp_path / "arm4.toml"
    path.write_text(text.replace(old, new, 1))
    (tmp_path / "arm4.urdf").write_text(data_path("hardware", "arm4.urdf").read_text())
    for argv in (
        ["hw", "status", "--once", "--servo-map", str(path), "--port", "/nonexistent"],
        ["sim", "servo-bus", "--servo-map", str(path), "--duration", "0.1"],
    ):
        code, err = run_cli(argv, capsys)
        assert code == 2 and "Traceback" not in err
        assert str(path) in err and key in err and fragment in err, err


# -- options ---------------------------------------------------------------------------------

OPTIONS = [
    (["hw", "scan", "--port", "/dev/null", "--latency-ms", "nan"], "--latency-ms"),
    (["hw", "scan", "--port", "/dev/null", "--latency-ms", "inf"], "--latency-ms"),
    (["hw", "status", "--retries", "-1"], "--retries"),
    (["hw", "jog", "--joint", "elbow", "--deg", "nan"], "--deg"),
    (["hw", "jog", "--joint", "elbow", "--deg", "5", "--timeout", "-1"], "--timeout"),
    (["sim", "servo-bus", "--return-delay", "-1"], "--return-delay"),
    (["sim", "servo-bus", "--return-delay", "300"], "--return-delay"),
    (["sim", "servo-bus", "--drop", "2"], "--drop"),
    (["sim", "servo-bus", "--corrupt", "nan"], "--corrupt"),
    (["sim", "servo-bus", "--silent", "999"], "--silent"),
    (["bench", "bus", "--cycles", "0"], "--cycles"),
    (["hw", "jog", "--joint", "elbow", "--deg", "5", "--tol-deg", "1e308"], "--tol-deg"),
    (["calibrate", "joints", "--margin-deg", "-5"], "--margin-deg"),
]


@pytest.mark.parametrize(("argv", "option"), OPTIONS, ids=[" ".join(a) for a, _ in OPTIONS])
def test_bad_hw_option(capsys: pytest.CaptureFixture[str], argv: list[str], option: str) -> None:
    code, err = run_cli(argv, capsys)
    assert code == 2 and "Traceback" not in err
    assert f"argument {option}: expected" in err, err


def test_link_in_a_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    link = tmp_path / "no" / "bus"
    code, err = run_cli(["sim", "servo-bus", "--link", str(link), "--duration", "0.1"], capsys)
    assert code == 2
    assert err == f"picker: error: --link {link}: folder {link.parent} does not exist\n"


def test_second_emulator_does_not_take_a_live_link(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    link = tmp_path / "bus"
    first = subprocess.Popen(
        [sys.executable, "-m", "picker", "sim", "servo-bus", "--link", str(link)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert first.stdout is not None
        pty = first.stdout.readline().decode().strip()  # printed once the link is up
        assert os.readlink(link) == pty
        code, err = run_cli(["sim", "servo-bus", "--link", str(link), "--duration", "0.1"], capsys)
        assert code == 2
        assert f"process {first.pid} has open" in err and "choose another --link" in err, err
        assert os.readlink(link) == pty  # the live emulator keeps its name
    finally:
        first.terminate()
        first.wait(10)


# -- devices ---------------------------------------------------------------------------------


def test_port_lost_mid_session_is_the_typed_bus_error() -> None:
    """What a USB unplug looks like: the pty closes under an enabled arm."""
    emu = ServoBusEmulator(ARM4).start()
    arm = DynamixelArm(ARM4, port=emu.port)
    try:
        arm.enable()
        emu.stop()
        with pytest.raises(PortLostError) as e:
            for _ in range(50):  # the first read after the close may still see buffered bytes
                arm.read_positions()
        assert f"port {emu.port} lost" in str(e.value)
        with pytest.raises(PortLostError):  # and it stays lost
            arm.read_positions()
        errors = arm.stop()  # the safe stop reports, never raises
        assert errors and all(isinstance(x, PickerError) for x in errors)
    finally:
        arm.bus.close()
        emu.stop()


@pytest.fixture
def loopback(tmp_path: Path) -> Iterator[str]:
    """A pseudo-terminal that echoes every byte: a USB adapter with TX wired to RX."""
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def echo() -> None:
        while not stop.is_set():
            if select.select([master], [], [], 0.02)[0]:
                os.write(master, os.read(master, 4096))

    t = threading.Thread(target=echo, daemon=True)
    t.start()
    try:
        yield os.ttyname(slave)
    finally:
        stop.set()
        t.join(2)
        os.close(master)
        os.close(slave)


def test_loopback_is_recognised_by_scan_and_driver(loopback: str) -> None:
    with pytest.raises(EchoingPortError, match="echoes every byte"):
        scan_bus(loopback, protocols=(1.0,), ids=range(1, 6))
    with pytest.raises(EchoingPortError):
        DynamixelArm(ARM4, port=loopback).open()


def test_wrong_protocol_says_what_was_tried() -> None:
    # Protocol 1.0 servos; the arm5 map says 2.0.
    with ServoBusEmulator(ARM4) as emu, pytest.raises(ServoSetupError) as e:
        DynamixelArm(ARM5, port=emu.port, latency_ms=1).open()
    msg = str(e.value)
    assert "not answering: 1 (waist)" in msg
    assert "tried protocol 2.0 at 1000000 baud" in msg and "picker hw scan" in msg


def test_status_header_tells_a_servo_with_torque_off() -> None:
    servos = [
        ServoStatus(1, "waist", 0.0, torque_enabled=True),
        ServoStatus(2, "shoulder", 0.0, errors=("overload",), torque_enabled=False),
    ]
    text = format_status(ArmStatus(servos, torque_enabled=True))
    assert text.splitlines()[0] == "torque on, except on servo 2 (shoulder)"


# -- calibrate joints ------------------------------------------------------------------------


def test_unknown_joint_is_refused_before_torque_changes() -> None:
    with ServoBusEmulator(ARM4) as emu:
        arm = DynamixelArm(ARM4, port=emu.port)
        arm.enable()
        prompts: list[str] = []
        for kwargs in ({"joints": ["elbw"]}, {"margin_rad": -0.1}, {"margin_rad": math.nan}):
            with pytest.raises(CalibrationError, match="the arm was not touched"):
                calibrate_joints(arm, prompts.append, **kwargs)  # type: ignore[arg-type]
        assert prompts == []
        assert all(s.read("torque_enable") == 1 for s in emu.servos.values())
        arm.close()


def test_input_ending_is_a_calibration_error() -> None:
    def eof(text: str) -> None:
        raise EOFError

    with (
        ServoBusEmulator(ARM4) as emu,
        DynamixelArm(ARM4, port=emu.port) as arm,
        pytest.raises(CalibrationError, match="input ended"),
    ):
        calibrate_joints(arm, eof, joints=["elbow"])


def _map_with_trimmings(tmp_path: Path) -> Path:
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "arm4.urdf").write_text(data_path("hardware", "arm4.urdf").read_text())
    text = ARM4_PATH.read_text()
    text = text.replace('urdf = "arm4.urdf"', 'urdf = "urdf/arm4.urdf"  # kept relative')
    text = text.replace('port = "/dev/ttyUSB0"', 'port = "C:\\\\dev\\\\COM3"')
    text = text.replace(
        "zero_offset_ticks = 2048\nlimits_rad = [-1.6, 2.4]",
        "zero_offset_ticks = 2048  # elbow\nlimits_rad = [-1.6, 2.4]",
    )
    path = tmp_path / "arm4.toml"
    path.write_text(text)
    return path


def test_calibration_rewrite_changes_only_the_calibrated_keys(tmp_path: Path) -> None:
    path = _map_with_trimmings(tmp_path)
    before = path.read_text()
    smap = load_servo_map(path)
    result = JointCalibration("elbow", 3, 2000, (1000, 3700), (-1.5, 2.5))
    new, backup = write_calibration(smap, [result])
    after = path.read_text()
    assert backup is not None and backup.read_text() == before
    changed = [
        (a, b) for a, b in zip(before.splitlines(), after.splitlines(), strict=True) if a != b
    ]
    assert changed == [
        ("zero_offset_ticks = 2048  # elbow", "zero_offset_ticks = 2000  # elbow"),
        ("limits_rad = [-1.6, 2.4]", "limits_rad = [-1.5, 2.5]"),
    ]
    assert new.urdf == tmp_path / "urdf" / "arm4.urdf" and new.port == "C:\\dev\\COM3"
    assert load_servo_map(path).joints[2].zero_offset_ticks == 2000


def test_calibration_that_would_not_load_writes_nothing(tmp_path: Path) -> None:
    path = _map_with_trimmings(tmp_path)
    before = path.read_text()
    smap = load_servo_map(path)
    # Zero at tick 10: -1.5 rad is tick -968, outside the encoder; the loader rejects it.
    bad = JointCalibration("elbow", 3, 10, (0, 1000), (-1.5, 1.0))
    with pytest.raises(CalibrationError, match="would not load.*limits_rad"):
        write_calibration(smap, [bad])
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm4.toml", "urdf"]


def test_calibration_written_elsewhere_keeps_pointing_at_the_urdf(tmp_path: Path) -> None:
    path = _map_with_trimmings(tmp_path)
    (tmp_path / "out").mkdir()
    result = JointCalibration("elbow", 3, 2000, (1000, 3700), (-1.5, 2.5))
    new, _ = write_calibration(load_servo_map(path), [result], tmp_path / "out" / "arm4.toml")
    assert new.urdf.resolve() == (tmp_path / "urdf" / "arm4.urdf").resolve()
    assert load_servo_map(tmp_path / "out" / "arm4.toml").urdf.resolve() == new.urdf.resolve()


# -- one session per port ---------------------------------------------------------------------


def test_a_port_in_use_is_refused_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    """`hw torque off --port P` while a run holds P: refused, and the run's torque stays on."""
    with ServoBusEmulator(ARM4) as emu:
        arm = DynamixelArm(ARM4, port=emu.port, latency_ms=100.0)
        try:
            arm.enable()  # the run holding the port
            base = ["--servo-map", str(ARM4_PATH), "--port", emu.port, "--latency-ms", "100"]
            rc, err = run_cli(["hw", "torque", "off", *base], capsys)
            assert rc == 2
            assert f"serial port {emu.port!r} is in use" in err
            assert f"process {os.getpid()}" in err  # names who holds it
            assert len(err.strip().splitlines()) == 1
            assert all(s.read("torque_enable") == 1 for s in emu.servos.values())
        finally:
            arm.close()
        # Once the run has let go, the same command works.
        rc, _ = run_cli(["hw", "torque", "off", *base], capsys)
        assert rc == 0
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())


# -- values the parser lets through -----------------------------------------------------------

BAD_VALUES = [
    # an alarm that would never fire (NaN) or fire at once although asked for later
    (
        ["sim", "servo-bus", "--alarm", "2:overload:nan", "--duration", "0.1"],
        "--alarm '2:overload:nan'",
    ),
    (["sim", "servo-bus", "--alarm", "2:overload:1e400", "--duration", "0.1"], "finite"),
    (["sim", "servo-bus", "--alarm", "2:overload:-5", "--duration", "0.1"], ">= 0"),
    (
        ["sim", "servo-bus", "--alarm", "300:overload:1", "--duration", "0.1"],
        "no servo with ID 300",
    ),
    (["hw", "scan", "--port", "/dev/null", "--ids", "3-"], "--ids"),
    (["hw", "scan", "--port", "/dev/null", "--ids", "1-300"], "0..252"),
]


@pytest.mark.parametrize(("argv", "fragment"), BAD_VALUES, ids=[" ".join(a) for a, _ in BAD_VALUES])
def test_bad_value_is_a_one_line_error(
    capsys: pytest.CaptureFixture[str], argv: list[str], fragment: str
) -> None:
    code, err = run_cli(argv, capsys)
    assert code == 2 and "Traceback" not in err
    assert fragment in err and len(err.strip().splitlines()) == 1, err


def test_scan_at_a_baud_the_adapter_cannot_set_says_which_it_can(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with ServoBusEmulator(ARM4) as emu:
        code, err = run_cli(["hw", "scan", "--port", emu.port, "--baud", "12345"], capsys)
    assert code == 2
    assert "baud rate 12345" in err and "57600, 115200" in err and "1000000" in err


def test_jog_tolerance_below_the_encoder_resolution_is_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Half a tick (0.044 deg on an MX-28) is the closest a joint can come to a target:
    a tighter tolerance could only time out, after moving the arm."""
    with ServoBusEmulator(ARM4) as emu:
        base = ["--servo-map", str(ARM4_PATH), "--port", emu.port, "--latency-ms", "100"]
        code, err = run_cli(
            ["hw", "jog", "--joint", "elbow", "--deg", "5", "--tol-deg", "0.01", *base], capsys
        )
        assert code == 2 and "--tol-deg 0.01" in err and "0.044" in err
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())  # not moved


def test_the_baud_rates_named_are_the_ones_the_sdk_sets() -> None:
    from dynamixel_sdk import PortHandler

    from picker.hardware.ports import SDK_BAUDS

    handler = PortHandler("/dev/null")
    assert all(handler.getCFlagBaud(b) > 0 for b in SDK_BAUDS)
    assert handler.getCFlagBaud(1500000) < 0 and 1500000 not in SDK_BAUDS
