"""Control tables (shipped data) against the e-Manual's, as recorded in ../shared/refdata."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from picker.dynamixel.control_table import (
    ALARM_BITS_P1,
    HARDWARE_ERROR_BITS_P2,
    control_table,
    decode_errors,
    decode_status_error_p2,
    models,
    table_for_model_number,
)
from picker.dynamixel.servo_map import KNOWN_MODELS
from picker.errors import PickerError

REFDATA = Path(__file__).parents[1] / ".." / "shared" / "refdata"


@pytest.fixture(scope="module")
def ref() -> dict:
    path = REFDATA / "dynamixel" / "mx28_control_table.json"
    if not path.is_file():
        pytest.skip("../shared/refdata not present (only in CI and dev checkouts)")
    return json.loads(path.read_text())


@pytest.mark.parametrize(
    ("model", "key"), [("MX-28", "MX-28_protocol1"), ("MX-28(2.0)", "MX-28_protocol2")]
)
def test_table_matches_emanual(ref: dict, model: str, key: str) -> None:
    table = control_table(model)
    expected = {k: v for k, v in ref[key].items() if isinstance(v, dict) and "addr" in v}
    assert len(expected) > 30
    for name, e in expected.items():
        r = table[name]
        assert (r.addr, r.size) == (e["addr"], e["size"]), name
        if "init" in e:
            assert r.init == e["init"], name
    assert table.model_number == ref[key]["model_number"]["init"]


def test_p1_has_no_hardware_error_register(ref: dict) -> None:
    assert ref["MX-28_protocol1"]["hardware_error_status"] is None
    assert not control_table("MX-28").has("hardware_error_status")
    assert control_table("MX-28(2.0)")["hardware_error_status"].addr == 70


@pytest.mark.parametrize("model", models())
def test_registers_do_not_overlap_and_areas_split(model: str) -> None:
    t = control_table(model)
    regs = sorted(t.registers.values(), key=lambda r: r.addr)
    for a, b in zip(regs, regs[1:], strict=False):
        assert a.end <= b.addr, f"{model}: {a.name} overlaps {b.name}"
    # EEPROM first, then RAM, with one boundary (24 on P1 firmware, 64 on P2).
    assert all((r.area == "EEPROM") == (r.addr < t.eeprom_end) for r in regs)
    assert t.eeprom_end == (24 if t.protocol == 1.0 else 64)
    for name in (
        "model_number",
        "firmware_version",
        "present_position",
        "present_temperature",
        "moving",
    ):
        assert t[name].access == "R", name
    for name in (
        "id",
        "torque_enable",
        "goal_position",
        "status_return_level",
        "return_delay_time",
    ):
        assert t[name].access == "RW", name
    assert t.at(t["goal_position"].addr) is t["goal_position"]
    assert t.containing(t["goal_position"].addr + 1) is t["goal_position"]


def test_every_servo_map_model_has_a_table() -> None:
    for name, m in KNOWN_MODELS.items():
        t = control_table(name)
        assert t.model_number == m.model_number
        assert t.protocol in m.protocols
        assert table_for_model_number(m.model_number, t.protocol) is t


def test_x_series_current_registers() -> None:
    t = control_table("XM430-W350")
    assert t.model_number == 1020 and t["model_number"].init == 1020
    assert t["present_current"].addr == 126 and t["present_current"].signed
    assert t["profile_velocity"].addr == 112 and t["goal_position"].addr == 116


def test_unknown_model_and_register_errors_name_them() -> None:
    with pytest.raises(PickerError, match="AX-12"):
        control_table("AX-12")
    with pytest.raises(KeyError, match=r"MX-28.*'present_current'"):
        control_table("MX-28")["present_current"]


def test_register_codec_signed_and_unsigned() -> None:
    pos = control_table("MX-28(2.0)")["present_position"]
    assert pos.encode(-2) == b"\xfe\xff\xff\xff"
    assert pos.decode(b"\xfe\xff\xff\xff") == -2
    goal = control_table("MX-28")["goal_position"]
    assert goal.encode(0x1F4) == b"\xf4\x01" and goal.decode(b"\xf4\x01") == 500


def test_decode_errors() -> None:
    # The e-Manual's Protocol 1.0 example: error 0x24 = overload + overheating.
    assert decode_errors(1.0, 0x24) == ("overheating", "overload")
    assert decode_errors(1.0, 0x7F) == tuple(ALARM_BITS_P1[b] for b in range(7))
    assert decode_errors(2.0, 0b0011_1101) == tuple(
        HARDWARE_ERROR_BITS_P2[b] for b in (0, 2, 3, 4, 5)
    )
    assert decode_errors(2.0, 0) == ()
    assert decode_status_error_p2(0x87) == ("access", "alert")
    assert decode_status_error_p2(0x00) == ()
