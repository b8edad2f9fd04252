"""Properties (hypothesis): a mutated valid file is accepted or raises ConfigError, never
anything else; register encoding never wraps; the packet parser survives any byte stream
(issue 11)."""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import tomlkit
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from picker.camera import load_camera
from picker.camera.files import _Loader as CameraYamlLoader
from picker.dynamixel.control_table import (
    ACCELERATION_LIMIT_REGISTERS,
    VELOCITY_LIMIT_REGISTERS,
    Register,
    RegisterRangeError,
    control_table,
    models,
)
from picker.dynamixel.packets import PacketParser, instruction_packet, parse_all
from picker.dynamixel.servo_map import load_servo_map
from picker.dynamixel.units import from_si, limit_counts, unit_si
from picker.errors import ConfigError
from picker.fiducials import load_config
from picker.paths import data_path
from picker.sim.scene import load_scene
from picker.visual_servo.scenario import load_scenario


def _has_si_unit(reg: Register) -> bool:
    try:
        unit_si(reg)
    except ValueError:
        return False
    return True


SETTINGS = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

Key = str | int
_HOSTILE_VALUES: list[Any] = [
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    -1,
    -0.5,
    0,
    10**12,
    "x",
    "",
    True,
    [],
    [1],
    [1, 2, 3],
    {},
    {"a": 1},
]


def _paths(node: Any, prefix: tuple[Key, ...] = ()) -> list[tuple[Key, ...]]:
    """Every key and list element below ``node``, as paths of keys and indices."""
    out: list[tuple[Key, ...]] = []
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else ()
    )
    for k, v in items:
        out.append((*prefix, k))
        out += _paths(v, (*prefix, k))
    return out


def _parent(doc: Any, path: tuple[Key, ...]) -> Any:
    for k in path[:-1]:
        doc = doc[k]
    return doc


@st.composite
def mutated(draw: st.DrawFn, doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with 1-3 mutations: a key dropped or renamed, a value replaced by a hostile
    one (NaN, inf, huge, negative, zero, another type), or a number scaled."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, last = _parent(doc, path), path[-1]
        op = draw(st.sampled_from(["drop", "rename", "replace", "replace", "scale"]))
        if op == "drop":
            del parent[last]
        elif op == "rename" and isinstance(parent, dict):
            assert isinstance(last, str)
            new = draw(st.sampled_from([last + "s", last[:-1], last.upper(), "_" + last]))
            if new and new not in parent:
                parent[new] = parent.pop(last)
        elif op == "scale" and isinstance(parent[last], int | float):
            factor = draw(st.sampled_from([-1, 0, 1e-9, 1e9, -1e300]))
            parent[last] = parent[last] * factor
        else:
            parent[last] = copy.deepcopy(draw(st.sampled_from(_HOSTILE_VALUES)))
    return doc


def _write_toml(path: Path, doc: dict[str, Any]) -> Path:
    try:
        text = tomlkit.dumps(doc)
    except Exception:  # noqa: BLE001 - a document TOML cannot express (e.g. a list of mixed tables)
        text = "not = [valid"
    path.write_text(text)
    return path


def _check(load: Callable[[Path], Any], path: Path) -> Any:
    try:
        return load(path)
    except ConfigError as e:
        assert str(path) in str(e)
        return None


def _toml_doc(name: tuple[str, ...]) -> dict[str, Any]:
    return tomllib.loads(data_path(*name).read_text())


_SCENE = _toml_doc(("sim", "default.toml"))
_FIDUCIALS = _toml_doc(("calibration", "fiducials.toml"))
_SCENARIO = _toml_doc(("sim", "scenarios", "square.toml"))
_CAMERA = yaml.load(
    data_path("calibration", "sim_camera.yaml").read_text().replace("%YAML:1.0", "%YAML 1.1", 1),
    Loader=CameraYamlLoader,
)


@SETTINGS
@given(doc=mutated(_SCENE))
def test_mutated_scene_is_accepted_or_a_config_error(tmp_path: Path, doc: dict[str, Any]) -> None:
    scene = _check(load_scene, _write_toml(tmp_path / "scene.toml", doc))
    if scene is not None:
        numbers = [*scene.table_size, *scene.region_x, *scene.region_y, *scene.yaw_deg]
        numbers += [scene.block_side, scene.min_gap, *scene.lighting.intensity]
        assert all(math.isfinite(v) for v in numbers)
        assert (
            scene.region_x[0] <= scene.region_x[1] and scene.block_count[0] <= scene.block_count[1]
        )
        assert scene.min_gap >= 0 and all(min(b.size) > 0 for b in scene.bins)


@SETTINGS
@given(doc=mutated(_FIDUCIALS))
def test_mutated_fiducial_config_is_accepted_or_a_config_error(
    tmp_path: Path, doc: dict[str, Any]
) -> None:
    cfg = _check(load_config, _write_toml(tmp_path / "fid.toml", doc))
    if cfg is not None:
        assert isinstance(cfg.open_px, int) and cfg.hue_low_max < cfg.hue_high_min


@SETTINGS
@given(doc=mutated(_SCENARIO))
def test_mutated_scenario_is_accepted_or_a_config_error(
    tmp_path: Path, doc: dict[str, Any]
) -> None:
    sc = _check(load_scenario, _write_toml(tmp_path / "scenario.toml", doc))
    if sc is not None:
        assert sc.dt > 0 and sc.max_steps > 0 and math.isfinite(sc.stop_error_norm)


@SETTINGS
@given(doc=mutated(_CAMERA))
def test_mutated_camera_file_is_accepted_or_a_config_error(
    tmp_path: Path, doc: dict[str, Any]
) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(yaml.safe_dump(doc))
    cam = _check(load_camera, path)
    if cam is not None:
        assert cam.fx > 0 and cam.width > 0


_SERVO_MAP = _toml_doc(("hardware", "arm4.toml"))


@SETTINGS
@given(doc=mutated(_SERVO_MAP))
def test_mutated_servo_map_is_accepted_or_a_config_error(
    tmp_path: Path, doc: dict[str, Any]
) -> None:
    (tmp_path / "arm4.urdf").write_text("")
    smap = _check(load_servo_map, _write_toml(tmp_path / "arm4.toml", doc))
    if smap is not None:
        for s in smap.servos:
            table = control_table(s.model)
            for names, value in (
                (VELOCITY_LIMIT_REGISTERS, s.max_velocity),
                (ACCELERATION_LIMIT_REGISTERS, s.max_acceleration),
            ):
                reg = table[next(n for n in names if table.has(n))]
                reg.encode(limit_counts(reg, value))  # what enable() writes fits
            lo, hi = s.limit_ticks()
            assert 0 <= lo < hi < s.resolution


# --- register encoding ---------------------------------------------------------------------

_REGISTERS = sorted(
    {(m, r.name): r for m in models() for r in control_table(m).registers.values()}.items()
)
_SI_REGISTERS = [(k, r) for k, r in _REGISTERS if r.unit and _has_si_unit(r)]


@settings(max_examples=300, deadline=None)
@given(item=st.sampled_from(_REGISTERS), value=st.integers(-(2**40), 2**40))
def test_register_encoding_never_wraps(item: tuple[Any, Register], value: int) -> None:
    _, reg = item
    if reg.min_value <= value <= reg.max_value:
        data = reg.encode(value)
        assert len(data) == reg.size and reg.decode(data) == value
    else:
        with pytest.raises(RegisterRangeError, match=reg.name):
            reg.encode(value)


@settings(max_examples=200, deadline=None)
@given(
    item=st.sampled_from(_SI_REGISTERS),
    value=st.floats(-1e9, 1e9, allow_nan=False, allow_infinity=False),
)
def test_si_values_saturate_into_the_register(item: tuple[Any, Register], value: float) -> None:
    _, reg = item
    raw = from_si(reg, value)
    assert reg.decode(reg.encode(raw)) == raw  # fits: saturated, never wrapped


# --- the packet parser -------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(
    protocol=st.sampled_from([1.0, 2.0]),
    data=st.binary(max_size=300),
    cuts=st.lists(st.integers(0, 300), max_size=6),
)
def test_parser_survives_any_stream_in_any_chunking(
    protocol: float, data: bytes, cuts: list[int]
) -> None:
    whole = parse_all(protocol, data)
    p = PacketParser(protocol)
    got = []
    bounds = [0, *sorted(c for c in cuts if c <= len(data)), len(data)]
    for a, b in zip(bounds, bounds[1:], strict=False):
        got += p.feed(data[a:b])
    got += p.expire()
    assert [x.raw for x in got] == [x.raw for x in whole]
    ends = 0
    for pkt in whole:
        assert pkt.start >= ends and data[pkt.start : pkt.end] == pkt.raw
        ends = pkt.end


@settings(max_examples=150, deadline=None)
@given(
    protocol=st.sampled_from([1.0, 2.0]),
    servo_id=st.integers(0, 252),
    instruction=st.integers(0, 0x7F),
    params=st.binary(max_size=40),
    before=st.binary(max_size=40),
    after=st.binary(max_size=40),
)
def test_parser_finds_a_packet_behind_garbage(
    protocol: float, servo_id: int, instruction: int, params: bytes, before: bytes, after: bytes
) -> None:
    pkt = instruction_packet(protocol, servo_id, instruction, params)
    # Garbage without 0xFF cannot start a header, so nothing in it can swallow the packet.
    before = before.replace(b"\xff", b"\x00")
    found = parse_all(protocol, before + pkt + after)
    assert found and found[0].raw == pkt
    assert (found[0].id, found[0].instruction, found[0].start) == (
        servo_id,
        instruction,
        len(before),
    )
    assert found[0].params == params


def test_unknown_protocol_is_refused() -> None:
    with pytest.raises(ValueError, match="1.0 or 2.0"):
        PacketParser(3.0)
