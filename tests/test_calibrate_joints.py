"""``picker calibrate joints``: hand-guided zero offsets and ranges, written atomically.

The "hand" is the test: between prompts it sets the emulated servos' present positions, as
a person moving the limp arm would, and the driver reads them over the pseudo-terminal.
"""

from __future__ import annotations

import math
import re
import shutil

import pytest

from picker.calibration.joints import (
    CalibrationError,
    calibrate_joints,
    joint_calibration,
    write_calibration,
)
from picker.dynamixel.servo_map import load_servo_map
from picker.hardware.arm import DynamixelArm
from picker.paths import data_path
from picker.sim.servo_bus import ServoBusEmulator

TICK = 2 * math.pi / 4096

#: Where the "person" puts each joint: (zero pose, one end, other end), in ticks.
POSES = {
    "waist": (2100, 300, 3900),
    "shoulder": (1990, 3100, 900),  # direction -1
    "elbow": (2048, 1000, 3700),
    "wrist_pitch": (2200, 800, 3500),
}


class Hand:
    """Answers each prompt by moving the named joint's emulated servo to the next pose."""

    def __init__(self, emu: ServoBusEmulator, servo_map) -> None:
        self.emu = emu
        self.ids = {j.name: j.id for j in servo_map.joints}
        self.step: dict[str, int] = {}
        self.prompts: list[str] = []

    def __call__(self, text: str) -> None:
        self.prompts.append(text)
        name = re.search(r"joint '(\w+)'", text).group(1)
        k = self.step.get(name, 0)
        self.step[name] = k + 1
        servo = self.emu.servos[self.ids[name]]
        assert servo.read("torque_enable") == 0, "hand-guiding needs torque off"
        servo.write("present_position", POSES[name][k])


def test_calibrate_joints_writes_offsets_and_limits_with_backup(tmp_path) -> None:
    path = tmp_path / "arm4.toml"
    shutil.copy(data_path("hardware", "arm4.toml"), path)
    original = path.read_text()
    servo_map = load_servo_map(path)
    margin = 0.05
    with ServoBusEmulator(servo_map) as emu:
        arm = DynamixelArm(servo_map, port=emu.port, latency_ms=100.0)  # a loaded machine
        arm.open()
        arm.enable()  # calibration must switch torque off itself
        hand = Hand(emu, servo_map)
        results = calibrate_joints(arm, hand, margin_rad=margin)
        arm.close()
        assert all(s.read("torque_enable") == 0 for s in emu.servos.values())
    assert len(hand.prompts) == 3 * len(POSES)
    assert "zero pose" in hand.prompts[0] and "one end" in hand.prompts[1]

    new, backup = write_calibration(servo_map, results)
    assert backup == tmp_path / "arm4.toml.bak"
    assert backup.read_text() == original
    assert not list(tmp_path.glob(".*.tmp")), "no temporary file left behind"
    reloaded = load_servo_map(path)
    assert reloaded == new
    for j in reloaded.joints:
        zero, a, b = POSES[j.name]
        assert j.zero_offset_ticks == zero
        ends = sorted(j.direction * (t - zero) * TICK for t in (a, b))
        assert j.limits_rad == pytest.approx((ends[0] + margin, ends[1] - margin), abs=1e-9)
        assert j.limits_rad[0] < 0 < j.limits_rad[1]
        # The recorded ends map back to the recorded ticks (inside by the margin).
        assert j.rad_to_ticks(j.limits_rad[0] - margin) in (a, b)
    old = load_servo_map(backup)
    assert reloaded.gripper == old.gripper
    assert [j.direction for j in reloaded.joints] == [j.direction for j in old.joints]


def test_calibrate_one_joint_leaves_the_others(tmp_path) -> None:
    path = tmp_path / "arm4.toml"
    shutil.copy(data_path("hardware", "arm4.toml"), path)
    servo_map = load_servo_map(path)
    with (
        ServoBusEmulator(servo_map) as emu,
        DynamixelArm(servo_map, port=emu.port, latency_ms=100.0) as arm,
    ):
        results = calibrate_joints(arm, Hand(emu, servo_map), joints=["elbow"])
    new, _ = write_calibration(servo_map, results)
    assert [r.name for r in results] == ["elbow"]
    assert new.joints[2].zero_offset_ticks == POSES["elbow"][0]
    assert new.joints[:2] == servo_map.joints[:2] and new.joints[3] == servo_map.joints[3]


def test_zero_outside_the_range_is_refused() -> None:
    servo_map = load_servo_map(data_path("hardware", "arm4.toml"))
    with pytest.raises(CalibrationError, match="waist.*inside the range"):
        joint_calibration(servo_map, "waist", 3000, (1000, 2000))
    with pytest.raises(CalibrationError, match="no joint 'knee'"):
        joint_calibration(servo_map, "knee", 2048, (1000, 3000))
