"""CLI smoke tests: ``picker hw ...``, ``picker calibrate joints`` and ``picker bench bus``
against the emulated bus on a pseudo-terminal, through ``picker.cli.main``."""

from __future__ import annotations

import json
import math
import re
import shutil

import pytest

from picker.cli import main
from picker.dynamixel.servo_map import load_servo_map
from picker.paths import data_path
from picker.sim.servo_bus import ServoBusEmulator

ARM4 = data_path("hardware", "arm4.toml")
ARM5 = data_path("hardware", "arm5.toml")
#: A status timeout of 202 ms: the tools answer in time on a machine with its cores saturated.
LATENCY = ["--latency-ms", "100"]


def test_hw_scan_lists_ids_and_models(capsys) -> None:
    with ServoBusEmulator(load_servo_map(ARM5)) as emu:
        rc = main(["hw", "scan", "--port", emu.port, "--ids", "1-8", "--protocol", "2.0", *LATENCY])
    out = capsys.readouterr().out
    assert rc == 0
    rows = [line.split() for line in out.splitlines()[1:]]
    assert [(int(r[2]), int(r[3]), r[4]) for r in rows] == [
        (i, 30, "MX-28(2.0)") for i in range(1, 7)
    ]


def test_hw_scan_json_and_other_protocol(capsys) -> None:
    with ServoBusEmulator(load_servo_map(ARM4)) as emu:
        rc = main(
            [
                "hw",
                "scan",
                "--port",
                emu.port,
                "--ids",
                "4-6",
                "--json",
                "--protocol",
                "1.0",
                *LATENCY,
            ]
        )
    found = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert [(f["servo_id"], f["model_number"], f["model"], f["protocol"]) for f in found] == [
        (4, 29, "MX-28", 1.0),
        (5, 29, "MX-28", 1.0),
    ]


def test_hw_scan_missing_port_is_a_one_line_error(capsys) -> None:
    rc = main(["hw", "scan", "--port", "/dev/ttyUSB-picker-missing", "--ids", "1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("picker: error: serial port '/dev/ttyUSB-picker-missing' does not exist")
    assert len(err.strip().splitlines()) == 1


def test_hw_status_once_prints_every_servo(capsys) -> None:
    servo_map = load_servo_map(ARM4)
    start = {1: 2048 + 512}  # waist at +45 deg
    with ServoBusEmulator(servo_map, initial_ticks=start) as emu:
        emu.servos[3].inject_alarm("overheating")
        rc = main(
            ["hw", "status", "--once", "--servo-map", str(ARM4), "--port", emu.port, *LATENCY]
        )
        # A read-only tool: it changed nothing on the servos.
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())
    out = capsys.readouterr().out
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "torque off"
    rows = {int(line.split()[0]): line.split() for line in lines[2:]}
    assert sorted(rows) == [1, 2, 3, 4, 5]
    assert rows[1][1] == "waist" and float(rows[1][2]) == pytest.approx(45.0, abs=0.1)
    assert rows[3][-1] == "overheating" and rows[2][-1] == "-"


def test_hw_jog_and_torque(capsys, tmp_path) -> None:
    servo_map = load_servo_map(ARM4)
    with ServoBusEmulator(servo_map) as emu:
        base = ["--servo-map", str(ARM4), "--port", emu.port, *LATENCY]
        assert (
            main(["hw", "jog", "--joint", "elbow", "--deg", "20", "--tol-deg", "0.3", *base]) == 0
        )
        elbow = servo_map.joints[2]
        assert elbow.ticks_to_rad(emu.servos[3].read("present_position")) == pytest.approx(
            math.radians(20), abs=math.radians(0.3)
        )
        assert emu.servos[3].read("torque_enable") == 1  # on_stop = hold
        assert main(["hw", "torque", "off", *base]) == 0
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())
        assert main(["hw", "torque", "on", *base]) == 0
        assert all(s.read("torque_enable") == 1 for s in emu.servos.values())
        rc = main(["hw", "jog", "--joint", "knee", "--deg", "5", *base])
    out, err = capsys.readouterr()
    moved = re.search(r"elbow: 0\.00 -> (-?[0-9.]+) deg \(target 20\.00\)", out)
    assert moved and float(moved.group(1)) == pytest.approx(20.0, abs=0.3)
    assert "torque off" in out and "torque on" in out
    assert rc == 2 and "no joint 'knee'" in err


def test_calibrate_joints_cli(monkeypatch, capsys, tmp_path) -> None:
    path = tmp_path / "arm4.toml"
    shutil.copy(ARM4, path)
    servo_map = load_servo_map(path)
    with ServoBusEmulator(servo_map) as emu:
        poses = iter([2000, 1000, 3000])

        def enter(prompt: str) -> str:
            emu.servos[1].write("present_position", next(poses))
            return ""

        monkeypatch.setattr("builtins.input", enter)
        rc = main(
            [
                "calibrate",
                "joints",
                "--joint",
                "waist",
                "--servo-map",
                str(path),
                "--port",
                emu.port,
                *LATENCY,
            ]
        )
    out = capsys.readouterr().out
    assert rc == 0
    assert (tmp_path / "arm4.toml.bak").read_text() == ARM4.read_text()
    waist = load_servo_map(path).joints[0]
    assert waist.zero_offset_ticks == 2000
    margin = math.radians(3.0)
    assert waist.limits_rad == pytest.approx(
        (-1000 * 2 * math.pi / 4096 + margin, 1000 * 2 * math.pi / 4096 - margin)
    )
    assert f"wrote {path} (previous kept as {path}.bak)" in out


@pytest.mark.realtime  # the benchmark times real cycles over a pty
def test_bench_bus_prints_the_json_keys(capsys) -> None:
    rc = main(
        [
            "bench",
            "bus",
            "--cycles",
            "150",
            "--drop",
            "0.02",
            "--corrupt",
            "0.02",
            "--seed",
            "1",
            *LATENCY,
        ]
    )
    report = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in ("cycles", "cycles_per_s", "cycle_ms_median", "cycle_ms_p99", "retries", "errors"):
        assert key in report
    assert report["cycles"] == 150
    assert report["cycles_per_s"] > 0
    assert 0 < report["cycle_ms_median"] <= report["cycle_ms_p99"]
    injected = report["emulator"]["dropped"] + report["emulator"]["corrupted"]
    detected = report["faults"]["timeouts"] + report["faults"]["corrupt"]
    assert injected > 0 and 0.8 * injected <= detected <= injected
    # Within the retry budget: no cycle failed, and each detected fault cost one retry.
    assert report["errors"] == 0 and report["failures"] == 0
    assert report["retries"] == detected + report["faults"]["lost_writes"]
    # the baseline counts the retried packets too: at least the fault-free cycle's 160 bytes
    assert report["wire_ms_per_cycle"] >= 1.6 and report["bus_ratio"] > 0


@pytest.mark.realtime  # the benchmark times real cycles over a pty
@pytest.mark.parametrize(
    ("servo_map", "wire_bytes"),
    [
        # P1: SYNC_WRITE 23 + BULK_READ 22 + 5 status packets of 6 + 17 (goal .. moving)
        (ARM4, 23 + 22 + 5 * (6 + 17)),
        # P2: SYNC_WRITE 14 + 6 x 5, SYNC_READ 14 + 6 x 1, 6 x (11 + 31: goal .. temperature)
        (ARM5, 44 + 20 + 6 * (11 + 31)),
    ],
    ids=["arm4", "arm5"],
)
def test_bench_bus_baseline_is_the_wire_time_of_its_packets(capsys, servo_map, wire_bytes) -> None:
    rc = main(["bench", "bus", "--cycles", "30", "--servo-map", str(servo_map), *LATENCY])
    report = json.loads(capsys.readouterr().out)
    assert rc == 0 and report["retries"] == 0
    assert report["baud"] == 1_000_000
    # P2 byte-stuffs FF FF FD inside data: now and then a byte more
    assert wire_bytes <= report["wire_bytes_per_cycle"] <= wire_bytes * 1.01
    wire_ms = report["wire_bytes_per_cycle"] * 10 / 1e6 * 1e3  # 10 bits a byte at 1 Mbps
    assert report["wire_ms_per_cycle"] == pytest.approx(wire_ms, abs=1e-3)
    ratio = report["cycle_ms_median"] / report["wire_ms_per_cycle"]
    assert report["bus_ratio"] == pytest.approx(ratio, abs=2e-3)
