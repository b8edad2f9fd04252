"""The servo map: which Dynamixel drives which joint, and how ticks become radians.

A servo map is a TOML file next to the arm's URDF (see ``hardware/arm4.toml``)::

    [arm]
    name = "arm4"
    urdf = "arm4.urdf"        # relative to this file
    port = "/dev/ttyUSB0"
    on_stop = "hold"          # hold | disable

    [[joint]]
    name = "waist"            # the URDF joint
    id = 1
    model = "MX-28"
    protocol = 1.0
    baud = 1000000
    direction = 1             # +1 or -1
    zero_offset_ticks = 2048  # ticks at q = 0
    limits_rad = [-2.6, 2.6]
    max_velocity = 2.0        # rad/s
    max_acceleration = 8.0    # rad/s^2

    [gripper]
    name = "gripper"
    id = 5
    ...
    open_ticks = 2560
    closed_ticks = 2048
    max_opening = 0.05        # m between the fingers at open_ticks

Joint angle from ticks: ``q = direction * (ticks - zero_offset_ticks) * 2 pi / resolution``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np

from picker.config import Field, Int, Num, Pair, Str, Tables, TableSchema, config_error, load_toml
from picker.dynamixel.control_table import (
    ACCELERATION_LIMIT_REGISTERS,
    VELOCITY_LIMIT_REGISTERS,
    control_table,
    models,
)
from picker.dynamixel.units import unit_si
from picker.fileio import atomic_write_text


@dataclass(frozen=True)
class ServoModel:
    """A Dynamixel model's identity: the model number PING returns and its encoder."""

    name: str
    model_number: int
    protocols: tuple[float, ...]
    resolution: int  # ticks per turn


def _known_models() -> dict[str, ServoModel]:
    # Model numbers and encoders come from the control tables: one source for each fact.
    out = {}
    for name in models():
        t = control_table(name)
        out[name] = ServoModel(name, t.model_number, (t.protocol,), t.resolution)
    return out


#: Models the project knows: every model with a control table (``picker/dynamixel/tables``).
KNOWN_MODELS: dict[str, ServoModel] = _known_models()


def tick_rad(model: str) -> float:
    """One encoder tick of ``model`` [rad].

    >>> round(tick_rad("MX-28"), 6)
    0.001534
    """
    return 2 * math.pi / KNOWN_MODELS[model].resolution


_BAUDS = (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000)
#: Of those, the ones a Protocol 1.0 MX-28 has (Baud Rate register 2000000 / (n + 1), and
#: 250..252 for 2.25 to 3 Mbps): 4 Mbps is Protocol 2.0's.
_BAUDS_P1 = (9600, 57600, 115200, 1000000, 2000000, 3000000)


@dataclass(frozen=True)
class JointServo:
    """One servo driving one arm joint."""

    name: str
    id: int
    model: str
    protocol: float
    baud: int
    direction: int
    zero_offset_ticks: int
    limits_rad: tuple[float, float]
    max_velocity: float = 2.0
    max_acceleration: float = 8.0

    @property
    def resolution(self) -> int:
        """Encoder ticks per turn."""
        return KNOWN_MODELS[self.model].resolution

    @property
    def tick_rad(self) -> float:
        """One encoder tick [rad]."""
        return tick_rad(self.model)

    def ticks_to_rad(self, ticks: float) -> float:
        """Joint angle [rad] of a position in ticks."""
        return self.direction * (float(ticks) - self.zero_offset_ticks) * self.tick_rad

    def rad_to_ticks(self, q: float) -> int:
        """The tick nearest to joint angle ``q`` [rad] (not clamped)."""
        return int(round(self.zero_offset_ticks + self.direction * q / self.tick_rad))

    def limit_ticks(self) -> tuple[int, int]:
        """The lowest and highest tick whose angle lies within ``limits_rad`` (inclusive).

        Rounding a limit to its nearest tick may cross it by half a tick; these do not.
        """
        return _limit_ticks(self.zero_offset_ticks, self.direction, self.limits_rad, self.tick_rad)

    def goal_ticks(self, q: float) -> int:
        """The goal tick for joint angle ``q`` [rad]: nearest, kept within the limits."""
        lo, hi = self.limit_ticks()
        return min(max(self.rad_to_ticks(q), lo), hi)


@cache  # every control cycle asks, for every joint
def _limit_ticks(
    zero: int, direction: int, limits_rad: tuple[float, float], tick: float
) -> tuple[int, int]:
    a, b = (zero + direction * q / tick for q in limits_rad)
    lo, hi = min(a, b), max(a, b)
    return math.ceil(lo - 1e-9), math.floor(hi + 1e-9)


@dataclass(frozen=True)
class GripperServo(JointServo):
    """The gripper's servo: ``opening`` (m) maps linearly between closed and open ticks."""

    open_ticks: int = 2560
    closed_ticks: int = 2048
    max_opening: float = 0.05

    def opening_to_ticks(self, opening: float) -> int:
        f = min(max(opening / self.max_opening, 0.0), 1.0)
        return int(round(self.closed_ticks + f * (self.open_ticks - self.closed_ticks)))

    def ticks_to_opening(self, ticks: float) -> float:
        span = self.open_ticks - self.closed_ticks
        return float(np.clip((ticks - self.closed_ticks) / span, 0.0, 1.0)) * self.max_opening


@dataclass(frozen=True)
class ServoMap:
    """The whole arm: joints in kinematic order, then the gripper."""

    path: Path
    name: str
    urdf: Path
    port: str
    on_stop: str
    joints: tuple[JointServo, ...]
    gripper: GripperServo

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def servos(self) -> tuple[JointServo, ...]:
        return (*self.joints, self.gripper)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.limits_rad[0] for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.limits_rad[1] for j in self.joints])

    def with_joint(self, joint: JointServo) -> ServoMap:
        """A copy with one joint's entry replaced (matched by name)."""
        joints = tuple(joint if j.name == joint.name else j for j in self.joints)
        return replace(self, joints=joints)


def _servo_fields(gripper: bool) -> dict[str, Field]:
    fields: dict[str, Field] = {
        "name": Str(),
        "id": Int(ge=0, le=252),
        "model": Str(choices=tuple(sorted(KNOWN_MODELS))),
        "protocol": Num(choices=(1.0, 2.0)),
        "baud": Int(choices=_BAUDS),
        "direction": Int(choices=(1, -1)),
        "zero_offset_ticks": Int(ge=0),
        "limits_rad": Pair(Num(ge=-2 * math.pi, le=2 * math.pi), strict=True),
        "max_velocity": Num(gt=0, default=JointServo.max_velocity),
        "max_acceleration": Num(gt=0, default=JointServo.max_acceleration),
    }
    if gripper:
        fields |= {
            "open_ticks": Int(ge=0),
            "closed_ticks": Int(ge=0),
            "max_opening": Num(gt=0, le=0.5),
        }
    return fields


def _servo_label(key: str, i: int, raw: dict) -> str:
    name = raw.get("name")
    return f"{key}[{i}][{name}]" if isinstance(name, str) else f"{key}[{i}]"


#: The servo map's declaration; rules between keys (encoder range, IDs) are in the loader.
SERVO_MAP_SCHEMA = TableSchema(
    {
        "arm": TableSchema(
            {
                "name": Str(),
                "urdf": Str(),
                "port": Str(default="/dev/ttyUSB0"),
                "on_stop": Str(choices=("hold", "disable"), default="hold"),
            }
        ),
        "joint": Tables(TableSchema(_servo_fields(False)), min_len=1, label=_servo_label),
        "gripper": TableSchema(_servo_fields(True)),
    }
)


def _motion_limit_problem(model: str, key: str, value: float) -> str | None:
    """Why ``value`` does not fit the model's own limit register, or None.

    The firmware register is how the limit reaches the servo; a value past what it holds
    would have to be clamped or (as it once was) wrapped to 0, which means "no limit".
    """
    table = control_table(model)
    names = VELOCITY_LIMIT_REGISTERS if key == "max_velocity" else ACCELERATION_LIMIT_REGISTERS
    name = next((n for n in names if table.has(n)), None)
    if name is None:
        return None
    reg = table[name]
    # limit_counts(reg, value) <= max_value, without making an int of a huge value.
    if value / unit_si(reg) + 1e-9 < reg.max_value + 1:
        return None
    unit = "rad/s" if key == "max_velocity" else "rad/s^2"
    most = reg.max_value * unit_si(reg)
    return (
        f"{value:g} {unit} is more than {model}'s {name} register holds "
        f"({reg.max_value} counts = {most:.4g} {unit})"
    )


def _check_servo(path: Path, key: str, t: dict, gripper: bool) -> JointServo:
    """Rules between one servo's keys; ``t`` is its checked table."""
    model = KNOWN_MODELS[t["model"]]
    if t["protocol"] not in model.protocols:
        raise config_error(
            path,
            f"{key}.protocol",
            f"{model.name} speaks protocol {model.protocols}, not {t['protocol']}",
        )
    if t["protocol"] < 2 and t["baud"] not in _BAUDS_P1:
        raise config_error(
            path,
            f"{key}.baud",
            f"{t['baud']} is not a baud rate of {model.name} on protocol 1.0 "
            f"(one of {', '.join(map(str, _BAUDS_P1))})",
        )
    res = model.resolution
    ticks = (
        ("zero_offset_ticks", "open_ticks", "closed_ticks") if gripper else ("zero_offset_ticks",)
    )
    for k in ticks:
        if not t[k] < res:
            raise config_error(path, f"{key}.{k}", f"{t[k]} outside 0..{res - 1}")
    for k in ("max_velocity", "max_acceleration"):
        problem = _motion_limit_problem(model.name, k, t[k])
        if problem:
            raise config_error(path, f"{key}.{k}", problem)
    servo: JointServo
    if gripper:
        if t["open_ticks"] == t["closed_ticks"]:
            raise config_error(path, f"{key}.open_ticks", "open_ticks equals closed_ticks")
        servo = GripperServo(**t)
    else:
        servo = JointServo(**t)
    for side, q in zip(("min", "max"), servo.limits_rad, strict=True):
        tick = servo.rad_to_ticks(q)
        if not 0 <= tick < res:
            raise config_error(
                path,
                f"{key}.limits_rad",
                f"{side} limit {q:.3f} rad is tick {tick}, outside the encoder's 0..{res - 1}",
            )
    return servo


def load_servo_map(path: str | Path) -> ServoMap:
    """Load and validate a servo map TOML file.

    Raises:
        ConfigError: naming the file, the key and the problem.

    Example:
        >>> from picker.paths import data_path
        >>> load_servo_map(data_path("hardware", "arm4.toml")).joint_names
        ('waist', 'shoulder', 'elbow', 'wrist_pitch')
    """
    path = Path(path)
    doc = load_toml(path, SERVO_MAP_SCHEMA, "servo map file")
    joints = tuple(
        _check_servo(path, f"joint[{i}][{t['name']}]", t, False) for i, t in enumerate(doc["joint"])
    )
    gripper = _check_servo(path, "gripper", doc["gripper"], True)
    assert isinstance(gripper, GripperServo)
    seen: dict[int, str] = {}
    for s in (*joints, gripper):
        if s.id in seen:
            raise config_error(
                path, None, f"servo ID {s.id} used by both {seen[s.id]!r} and {s.name!r}"
            )
        seen[s.id] = s.name
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        raise config_error(path, "joint", f"duplicate joint names in {names}")
    arm = doc["arm"]
    return ServoMap(
        path=path,
        name=arm["name"],
        urdf=path.parent / arm["urdf"],
        port=arm["port"],
        on_stop=arm["on_stop"],
        joints=joints,
        gripper=gripper,
    )


def _q(text: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's (a Windows port path stays valid)."""
    return json.dumps(text, ensure_ascii=False)


def _servo_toml(s: JointServo) -> list[str]:
    lines = [
        f"name = {_q(s.name)}",
        f"id = {s.id}",
        f"model = {_q(s.model)}",
        f"protocol = {s.protocol:.1f}",
        f"baud = {s.baud}",
        f"direction = {s.direction}",
        f"zero_offset_ticks = {s.zero_offset_ticks}",
        f"limits_rad = [{s.limits_rad[0]!r}, {s.limits_rad[1]!r}]",
        f"max_velocity = {s.max_velocity!r}",
        f"max_acceleration = {s.max_acceleration!r}",
    ]
    if isinstance(s, GripperServo):
        lines += [
            f"open_ticks = {s.open_ticks}",
            f"closed_ticks = {s.closed_ticks}",
            f"max_opening = {s.max_opening!r}",
        ]
    return lines


def dumps_servo_map(m: ServoMap) -> str:
    """TOML text of a servo map (round-trips through :func:`load_servo_map`)."""
    out = [
        "[arm]",
        f"name = {_q(m.name)}",
        f"urdf = {_q(Path(m.urdf).name)}",
        f"port = {_q(m.port)}",
        f"on_stop = {_q(m.on_stop)}",
        "",
    ]
    for j in m.joints:
        out += ["[[joint]]", *_servo_toml(j), ""]
    out += ["[gripper]", *_servo_toml(m.gripper), ""]
    return "\n".join(out)


def save_servo_map(m: ServoMap, path: str | Path) -> Path | None:
    """Write atomically, keeping the previous file as ``<path>.bak``; returns the backup path."""
    return atomic_write_text(path, dumps_servo_map(m), backup=True)
