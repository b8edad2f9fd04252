"""Servo map: the shipped maps, tick conversion, atomic save with backup, and bad files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from picker.dynamixel.servo_map import dumps_servo_map, load_servo_map, save_servo_map
from picker.errors import ConfigError
from picker.paths import data_path

ARM4 = data_path("hardware", "arm4.toml")


class TestShipped:
    def test_arm4_is_seed_003_arm(self) -> None:
        m = load_servo_map(ARM4)
        assert m.joint_names == ("waist", "shoulder", "elbow", "wrist_pitch")
        assert [s.id for s in m.servos] == [1, 2, 3, 4, 5]
        assert {s.model for s in m.servos} == {"MX-28"}
        assert {s.protocol for s in m.servos} == {1.0}
        assert m.urdf.is_file()

    def test_arm5_has_wrist_roll_and_protocol_2(self) -> None:
        m = load_servo_map(data_path("hardware", "arm5.toml"))
        assert m.joint_names[-1] == "wrist_roll"
        assert len(m.servos) == 6
        assert {s.protocol for s in m.servos} == {2.0}


class TestTicks:
    def test_zero_offset_and_direction(self) -> None:
        m = load_servo_map(ARM4)
        shoulder = m.joints[1]
        assert shoulder.direction == -1
        assert shoulder.ticks_to_rad(2048) == 0.0
        assert shoulder.ticks_to_rad(2048 + 1024) == pytest.approx(-math.pi / 2)
        assert shoulder.rad_to_ticks(-math.pi / 2) == 3072

    def test_round_trip_quantises_to_one_tick(self) -> None:
        j = load_servo_map(ARM4).joints[0]
        for q in (-2.0, -0.3, 0.0001, 1.234):
            assert abs(j.ticks_to_rad(j.rad_to_ticks(q)) - q) <= math.pi / 4096 + 1e-12

    def test_gripper_opening(self) -> None:
        g = load_servo_map(ARM4).gripper
        assert g.opening_to_ticks(0.0) == g.closed_ticks
        assert g.opening_to_ticks(g.max_opening) == g.open_ticks
        assert g.ticks_to_opening(g.opening_to_ticks(0.02)) == pytest.approx(0.02, abs=1e-4)


class TestSave:
    def test_round_trip_and_backup(self, tmp_path: Path) -> None:
        m = load_servo_map(ARM4)
        dst = tmp_path / "arm4.toml"
        (tmp_path / "arm4.urdf").write_text("")
        assert save_servo_map(m, dst) is None  # nothing to back up yet
        m2 = load_servo_map(dst)
        assert m2.joints == m.joints and m2.gripper == m.gripper
        changed = m2.with_joint(
            type(m2.joints[0])(**{**m2.joints[0].__dict__, "zero_offset_ticks": 2000})
        )
        bak = save_servo_map(changed, dst)
        assert bak is not None and load_servo_map(bak).joints[0].zero_offset_ticks == 2048
        assert load_servo_map(dst).joints[0].zero_offset_ticks == 2000


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "map.toml"
    p.write_text(text)
    return p


class TestBadFiles:
    @pytest.mark.parametrize(
        ("old", "new", "match"),
        [
            ("id = 2\n", "id = 1\n", "servo ID 1 used by both"),
            ("direction = -1", "direction = 0", r"joint\[1\]\[shoulder\].direction"),
            (
                'model = "MX-28"',
                'model = "AX-12"',
                r"joint\[0\]\[waist\].model: expected one of .*got 'AX-12'",
            ),
            ("limits_rad = [-2.6, 2.6]", "limits_rad = [-3.5, 2.6]", "outside the encoder"),
            ("limits_rad = [-1.8, 1.8]", "limits_rad = [1.8, -1.8]", "min < max"),
            (
                "baud = 1000000\ndirection = -1",
                "baud = 12345\ndirection = -1",
                r"baud: .*got 12345",
            ),
            (
                "zero_offset_ticks = 2048\nlimits_rad = [-1.8, 1.8]",
                "zero_offset_ticks = 5000\nlimits_rad = [-1.8, 1.8]",
                "zero_offset_ticks",
            ),
            ("open_ticks = 2560", "open_ticks = 2048", "open_ticks equals closed_ticks"),
            (
                "protocol = 1.0\nbaud = 1000000\ndirection = -1",
                "protocol = 2.0\nbaud = 1000000\ndirection = -1",
                "speaks protocol",
            ),
        ],
    )
    def test_names_file_key_and_problem(
        self, tmp_path: Path, old: str, new: str, match: str
    ) -> None:
        text = ARM4.read_text()
        assert old in text, old
        p = _write(tmp_path, text.replace(old, new, 1))
        with pytest.raises(ConfigError, match=match) as e:
            load_servo_map(p)
        assert str(p) in str(e.value)

    def test_missing_file(self, tmp_path: Path) -> None:
        with pytest.raises(ConfigError, match="file not found"):
            load_servo_map(tmp_path / "nope.toml")

    def test_not_toml(self, tmp_path: Path) -> None:
        with pytest.raises(ConfigError, match="not valid TOML"):
            load_servo_map(_write(tmp_path, "[arm\nname="))

    def test_missing_key(self, tmp_path: Path) -> None:
        p = _write(tmp_path, ARM4.read_text().replace("zero_offset_ticks = 2048\n", "", 1))
        with pytest.raises(ConfigError, match=r"joint\[0\]\[waist\].zero_offset_ticks: missing"):
            load_servo_map(p)

    def test_dump_is_loadable_text(self) -> None:
        text = dumps_servo_map(load_servo_map(ARM4))
        assert "[[joint]]" in text and 'name = "wrist_pitch"' in text


def test_saved_strings_are_escaped(tmp_path: Path) -> None:
    """A Windows port path once made TOML that no longer parsed."""
    from dataclasses import replace

    (tmp_path / "arm4.urdf").write_text("")
    m = replace(load_servo_map(ARM4), port='C:\\dev\\COM3 "x"')
    save_servo_map(m, tmp_path / "arm4.toml")
    assert load_servo_map(tmp_path / "arm4.toml").port == 'C:\\dev\\COM3 "x"'
