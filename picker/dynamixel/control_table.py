"""Dynamixel control tables per model, loaded from data (``picker/dynamixel/tables/*.json``).

A control table maps register names to (address, size, access, area). The driver and the
emulated bus both look registers up by name, so supporting a new model means adding a table
file, not code branches::

    t = control_table("MX-28")
    t["goal_position"].addr      # 30 on Protocol 1.0 firmware, 116 on MX-28(2.0)

Error bits: Protocol 1.0 reports alarms in the status packet's error byte
(:data:`ALARM_BITS_P1`); Protocol 2.0 has a Hardware Error Status register
(:data:`HARDWARE_ERROR_BITS_P2`), flagged by the alert bit (0x80) of the status error byte,
whose low 7 bits carry the instruction's result (:data:`STATUS_ERRORS_P2`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cache
from importlib import resources

from picker.errors import PickerError

#: Protocol 1.0 status error byte: bit -> name.
ALARM_BITS_P1: dict[int, str] = {
    0: "input_voltage",
    1: "angle_limit",
    2: "overheating",
    3: "range",
    4: "checksum",
    5: "overload",
    6: "instruction",
}

#: Protocol 2.0 Hardware Error Status register: bit -> name (bits 1, 6, 7 unused).
HARDWARE_ERROR_BITS_P2: dict[int, str] = {
    0: "input_voltage",
    2: "overheating",
    3: "encoder",
    4: "electrical_shock",
    5: "overload",
}

#: Protocol 2.0 status error byte, low 7 bits: the instruction's result code -> name.
STATUS_ERRORS_P2: dict[int, str] = {
    0x01: "result_fail",
    0x02: "instruction",
    0x03: "crc",
    0x04: "data_range",
    0x05: "data_length",
    0x06: "data_limit",
    0x07: "access",
}

#: Protocol 2.0 status error byte: set when Hardware Error Status is non-zero.
ALERT_BIT_P2 = 0x80

#: Table file per firmware family; each lists the models (name -> model number) it covers.
_TABLE_FILES = ("mx28_p1.json", "mx28_p2.json", "x_series.json")


class UnknownModelError(PickerError):
    """No control table for a model name or model number."""


class RegisterRangeError(PickerError):
    """A value does not fit its register (refused, never wrapped)."""

    def __init__(self, reg: Register, value: int) -> None:
        self.register, self.value = reg, value
        super().__init__(
            f"register {reg.name} ({reg.size} byte{'s' if reg.size > 1 else ''}) holds "
            f"{reg.min_value}..{reg.max_value}, got {value}: refused (not wrapped)"
        )


#: Registers that shape a servo's own motion towards its goal, in order of preference.
VELOCITY_LIMIT_REGISTERS = ("profile_velocity", "moving_speed")
ACCELERATION_LIMIT_REGISTERS = ("profile_acceleration", "goal_acceleration")


@dataclass(frozen=True)
class Register:
    """One control-table item.

    Attributes:
        name: snake_case name as in the e-Manual (``goal_position``).
        addr: first byte's address.
        size: bytes (1, 2 or 4), little-endian on the wire.
        access: ``"R"`` (read only) or ``"RW"``.
        area: ``"EEPROM"`` (kept over power cycles; P2 locks it while torque is on) or ``"RAM"``.
        init: factory value, None where the e-Manual gives none (set by the firmware at boot).
        unit: human-readable unit of one count, for tools and docs.
        signed: two's complement (P2 positions, velocities, loads).
    """

    name: str
    addr: int
    size: int
    access: str
    area: str
    init: int | None
    unit: str | None = None
    signed: bool = False

    @property
    def end(self) -> int:
        """One past the last byte's address."""
        return self.addr + self.size

    @property
    def writable(self) -> bool:
        return self.access == "RW"

    @property
    def min_value(self) -> int:
        """The smallest value the register holds (two's complement when signed)."""
        return -(1 << (8 * self.size - 1)) if self.signed else 0

    @property
    def max_value(self) -> int:
        """The largest value the register holds."""
        return (1 << (8 * self.size - (1 if self.signed else 0))) - 1

    def decode(self, data: bytes | bytearray | memoryview) -> int:
        """The register's value from its little-endian bytes."""
        return int.from_bytes(data[: self.size], "little", signed=self.signed)

    def encode(self, value: int) -> bytes:
        """Little-endian bytes of ``value``.

        Raises:
            RegisterRangeError: ``value`` does not fit: it is never wrapped (256 in a byte
                would be 0, which in a limit register means "no limit").
        """
        v = int(value)
        if not self.min_value <= v <= self.max_value:
            raise RegisterRangeError(self, v)
        return v.to_bytes(self.size, "little", signed=self.signed)


@dataclass(frozen=True)
class ControlTable:
    """The control table of one model.

    Attributes:
        model: the model's name (``"MX-28"``).
        model_number: what PING and the ``model_number`` register return.
        protocol: the firmware's protocol, 1.0 or 2.0.
        registers: by name.
        resolution: encoder ticks per turn.
    """

    model: str
    model_number: int
    protocol: float
    registers: dict[str, Register]
    resolution: int = 4096
    _by_addr: dict[int, Register] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        for r in self.registers.values():
            self._by_addr[r.addr] = r

    def __getitem__(self, name: str) -> Register:
        try:
            return self.registers[name]
        except KeyError:
            raise KeyError(
                f"{self.model} (protocol {self.protocol}) has no register {name!r}; "
                f"known: {', '.join(self.registers)}"
            ) from None

    def at(self, addr: int) -> Register | None:
        """The register that starts at ``addr``, or None."""
        return self._by_addr.get(addr)

    def containing(self, addr: int) -> Register | None:
        """The register whose bytes include ``addr``, or None (a gap or past the end)."""
        for r in self.registers.values():
            if r.addr <= addr < r.end:
                return r
        return None

    def has(self, name: str) -> bool:
        return name in self.registers

    @property
    def size(self) -> int:
        """Bytes of the whole table (one past the highest register's last byte)."""
        return max(r.end for r in self.registers.values())

    @property
    def eeprom_end(self) -> int:
        """First RAM address: EEPROM is ``[0, eeprom_end)``."""
        return min(r.addr for r in self.registers.values() if r.area == "RAM")


def _load_file(fname: str) -> tuple[float, int, dict[str, int], dict[str, Register]]:
    text = resources.files("picker.dynamixel").joinpath("tables", fname).read_text()
    doc = json.loads(text)
    regs = {
        name: Register(
            name=name,
            addr=int(r["addr"]),
            size=int(r["size"]),
            access=r["access"],
            area=r["area"],
            init=r.get("init"),
            unit=r.get("unit"),
            signed=bool(r.get("signed", False)),
        )
        for name, r in doc["registers"].items()
    }
    for r in regs.values():
        if (
            r.access not in ("R", "RW")
            or r.area not in ("EEPROM", "RAM")
            or r.size not in (1, 2, 4)
        ):
            raise PickerError(
                f"picker/dynamixel/tables/{fname}: register {r.name!r} is malformed: {r}"
            )
    models = {k: int(v) for k, v in doc["models"].items()}
    return float(doc["protocol"]), int(doc["resolution"]), models, regs


@cache
def _all_tables() -> dict[str, ControlTable]:
    tables: dict[str, ControlTable] = {}
    for fname in _TABLE_FILES:
        protocol, resolution, models, regs = _load_file(fname)
        for model, number in models.items():
            mn = regs["model_number"]
            # One file may serve several models: each gets its own model number as init.
            own = dict(
                regs, model_number=Register(mn.name, mn.addr, mn.size, mn.access, mn.area, number)
            )
            tables[model] = ControlTable(model, number, protocol, own, resolution=resolution)
    return tables


def control_table(model: str) -> ControlTable:
    """The control table of a model by name (``"MX-28"``, ``"MX-28(2.0)"``, ``"XM430-W350"``).

    Raises:
        UnknownModelError: naming the model and the models that have a table.
    """
    tables = _all_tables()
    if model not in tables:
        raise UnknownModelError(f"no control table for model {model!r}; known: {sorted(tables)}")
    return tables[model]


def table_for_model_number(model_number: int, protocol: float) -> ControlTable:
    """The control table whose model number a PING returned.

    Raises:
        UnknownModelError: no known model has that number on that protocol.
    """
    for t in _all_tables().values():
        if t.model_number == model_number and t.protocol == protocol:
            return t
    raise UnknownModelError(
        f"no control table for model number {model_number} on protocol {protocol}"
    )


def models() -> tuple[str, ...]:
    """Model names that have a control table."""
    return tuple(_all_tables())


def decode_errors(protocol: float, value: int) -> tuple[str, ...]:
    """Names of the alarm bits set in ``value``.

    Args:
        protocol: 1.0 (``value`` is the status packet's error byte) or 2.0 (``value`` is the
            Hardware Error Status register).
        value: the byte.

    Returns:
        Names in bit order, e.g. ``("overheating", "overload")``; unnamed set bits appear as
        ``"bit7"``.
    """
    bits = ALARM_BITS_P1 if protocol < 2 else HARDWARE_ERROR_BITS_P2
    return tuple(bits.get(b, f"bit{b}") for b in range(8) if value >> b & 1)


def decode_status_error_p2(error: int) -> tuple[str, ...]:
    """Names in a Protocol 2.0 status error byte: the result code and ``"alert"``."""
    out = []
    if error & 0x7F:
        out.append(STATUS_ERRORS_P2.get(error & 0x7F, f"error_{error & 0x7F:#04x}"))
    if error & ALERT_BIT_P2:
        out.append("alert")
    return tuple(out)
