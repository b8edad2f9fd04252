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

import math
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np

from picker.dynamixel.control_table import control_table, models
from picker.errors import ConfigError
from picker.fileio import atomic_write_text
from picker.tomlfile import read_toml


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


def _get(table: dict, key: str, typ: type | tuple[type, ...], path: Path, where: str):
    if key not in table:
        raise ConfigError(path, "missing", key=f"{where}.{key}")
    value = table[key]
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, typ) or isinstance(value, bool):
        tname = typ.__name__ if isinstance(typ, type) else "/".join(t.__name__ for t in typ)
        raise ConfigError(path, f"expected {tname}, got {value!r}", key=f"{where}.{key}")
    return value


def _parse_servo(t: dict, path: Path, where: str, gripper: bool) -> JointServo:
    name = _get(t, "name", str, path, where)
    where = f"{where}[{name}]"
    sid = _get(t, "id", int, path, where)
    if not 0 <= sid <= 252:
        raise ConfigError(path, f"servo ID {sid} outside 0..252", key=f"{where}.id")
    model = _get(t, "model", str, path, where)
    if model not in KNOWN_MODELS:
        raise ConfigError(
            path, f"unknown model {model!r}; known: {sorted(KNOWN_MODELS)}", key=f"{where}.model"
        )
    protocol = _get(t, "protocol", float, path, where)
    if protocol not in KNOWN_MODELS[model].protocols:
        raise ConfigError(
            path,
            f"{model} speaks protocol {KNOWN_MODELS[model].protocols}, not {protocol}",
            key=f"{where}.protocol",
        )
    baud = _get(t, "baud", int, path, where)
    if baud not in _BAUDS:
        raise ConfigError(path, f"baud {baud} not one of {_BAUDS}", key=f"{where}.baud")
    direction = _get(t, "direction", int, path, where)
    if direction not in (1, -1):
        raise ConfigError(
            path, f"direction must be 1 or -1, got {direction}", key=f"{where}.direction"
        )
    res = KNOWN_MODELS[model].resolution
    zero = _get(t, "zero_offset_ticks", int, path, where)
    if not 0 <= zero < res:
        raise ConfigError(path, f"{zero} outside 0..{res - 1}", key=f"{where}.zero_offset_ticks")
    lim = _get(t, "limits_rad", list, path, where)
    if len(lim) != 2 or not all(isinstance(v, int | float) for v in lim) or not lim[0] < lim[1]:
        raise ConfigError(
            path, f"expected [min, max] with min < max, got {lim!r}", key=f"{where}.limits_rad"
        )
    kw = dict(
        name=name,
        id=sid,
        model=model,
        protocol=protocol,
        baud=baud,
        direction=direction,
        zero_offset_ticks=zero,
        limits_rad=(float(lim[0]), float(lim[1])),
    )
    for opt in ("max_velocity", "max_acceleration"):
        if opt in t:
            v = _get(t, opt, float, path, where)
            if v <= 0:
                raise ConfigError(path, f"must be > 0, got {v}", key=f"{where}.{opt}")
            kw[opt] = v
    servo: JointServo
    if gripper:
        for k in ("open_ticks", "closed_ticks"):
            v = _get(t, k, int, path, where)
            if not 0 <= v < res:
                raise ConfigError(path, f"{v} outside 0..{res - 1}", key=f"{where}.{k}")
            kw[k] = v
        if kw["open_ticks"] == kw["closed_ticks"]:
            raise ConfigError(path, "open_ticks equals closed_ticks", key=f"{where}.open_ticks")
        kw["max_opening"] = _get(t, "max_opening", float, path, where)
        servo = GripperServo(**kw)
    else:
        servo = JointServo(**kw)
    for side, q in zip(("min", "max"), servo.limits_rad, strict=True):
        ticks = servo.rad_to_ticks(q)
        if not 0 <= ticks < res:
            raise ConfigError(
                path,
                f"{side} limit {q:.3f} rad is tick {ticks}, outside the encoder's 0..{res - 1}",
                key=f"{where}.limits_rad",
            )
    return servo


def load_servo_map(path: str | Path) -> ServoMap:
    """Load and validate a servo map TOML file.

    Raises:
        ConfigError: naming the file, the key and the problem.
    """
    path = Path(path)
    doc = read_toml(path)
    arm = doc.get("arm")
    if not isinstance(arm, dict):
        raise ConfigError(path, "missing [arm] table")
    name = _get(arm, "name", str, path, "arm")
    urdf = path.parent / _get(arm, "urdf", str, path, "arm")
    on_stop = arm.get("on_stop", "hold")
    if on_stop not in ("hold", "disable"):
        raise ConfigError(path, f"expected 'hold' or 'disable', got {on_stop!r}", key="arm.on_stop")
    joints_raw = doc.get("joint")
    if not isinstance(joints_raw, list) or not joints_raw:
        raise ConfigError(path, "missing [[joint]] entries")
    joints = tuple(_parse_servo(t, path, f"joint[{i}]", False) for i, t in enumerate(joints_raw))
    if "gripper" not in doc:
        raise ConfigError(path, "missing [gripper] table")
    gripper = _parse_servo(doc["gripper"], path, "gripper", True)
    assert isinstance(gripper, GripperServo)
    seen: dict[int, str] = {}
    for s in (*joints, gripper):
        if s.id in seen:
            raise ConfigError(path, f"servo ID {s.id} used by both {seen[s.id]!r} and {s.name!r}")
        seen[s.id] = s.name
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        raise ConfigError(path, f"duplicate joint names in {names}")
    return ServoMap(
        path=path,
        name=name,
        urdf=urdf,
        port=str(arm.get("port", "/dev/ttyUSB0")),
        on_stop=on_stop,
        joints=joints,
        gripper=gripper,
    )


def _servo_toml(s: JointServo) -> list[str]:
    lines = [
        f'name = "{s.name}"',
        f"id = {s.id}",
        f'model = "{s.model}"',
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
        f'name = "{m.name}"',
        f'urdf = "{Path(m.urdf).name}"',
        f'port = "{m.port}"',
        f'on_stop = "{m.on_stop}"',
        "",
    ]
    for j in m.joints:
        out += ["[[joint]]", *_servo_toml(j), ""]
    out += ["[gripper]", *_servo_toml(m.gripper), ""]
    return "\n".join(out)


def save_servo_map(m: ServoMap, path: str | Path) -> Path | None:
    """Write atomically, keeping the previous file as ``<path>.bak``; returns the backup path."""
    return atomic_write_text(path, dumps_servo_map(m), backup=True)
