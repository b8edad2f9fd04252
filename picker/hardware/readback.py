"""What the driver reads from every servo each cycle, and how it decodes it.

One group read per cycle fetches, from each servo, the span of its control table from the
lowest to the highest register in :data:`READBACK_REGISTERS` (those the model has). The
span is decoded by register name from the model's control table, so no model is special
here; loads become signed fractions through :mod:`picker.dynamixel.units`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from picker.dynamixel.control_table import (
    ALERT_BIT_P2,
    ControlTable,
    control_table,
    decode_errors,
)
from picker.dynamixel.servo_map import JointServo
from picker.dynamixel.units import load_fraction
from picker.hardware.bus import Reply

#: Alarm names that stop the arm (hardware faults, as opposed to rejected instructions).
ALARMS = frozenset(
    {"input_voltage", "angle_limit", "overheating", "overload", "electrical_shock", "encoder"}
)

#: Registers read back every cycle (those a model has; hardware_error_status is P2 only).
READBACK_REGISTERS = (
    "goal_position",
    "present_position",
    "present_load",
    "present_temperature",
    "hardware_error_status",
)


@dataclass
class ServoLayout:
    """A configured servo with its control table and the span the cycle reads."""

    cfg: JointServo
    table: ControlTable
    span: tuple[int, int]  # (start address, length)

    @classmethod
    def of(cls, cfg: JointServo, registers: tuple[str, ...] = READBACK_REGISTERS) -> ServoLayout:
        """The layout of ``cfg``'s model, spanning the ``registers`` it has."""
        table = control_table(cfg.model)
        regs = [table[n] for n in registers if table.has(n)]
        start = min(r.addr for r in regs)
        return cls(cfg, table, (start, max(r.end for r in regs) - start))

    def field(self, data: bytes, name: str) -> int | None:
        """Register ``name`` decoded from a reply to the span; None if the model lacks it."""
        if not self.table.has(name):
            return None
        reg = self.table[name]
        off = reg.addr - self.span[0]
        return reg.decode(data[off : off + reg.size])


@dataclass
class Readback:
    """What one cycle read from each servo (ticks; load as a fraction; degC)."""

    ticks: dict[int, int] = field(default_factory=dict)
    goal: dict[int, int] = field(default_factory=dict)
    load: dict[int, float] = field(default_factory=dict)
    temperature: dict[int, float] = field(default_factory=dict)
    errors: dict[int, tuple[str, ...]] = field(default_factory=dict)

    def alarms(self) -> dict[int, tuple[str, ...]]:
        """Servo ID -> the alarms among its errors, for the servos that have any."""
        out = {}
        for sid, names in self.errors.items():
            hit = tuple(n for n in names if n in ALARMS)
            if hit:
                out[sid] = hit
        return out


def decode_readback(servos: Mapping[int, ServoLayout], replies: Mapping[int, Reply]) -> Readback:
    """Decode every servo's reply to its span (loads in each joint's sense)."""
    rb = Readback()
    for sid, s in servos.items():
        r = replies[sid]
        rb.ticks[sid] = s.field(r.data, "present_position") or 0
        rb.goal[sid] = s.field(r.data, "goal_position") or 0
        temp = s.field(r.data, "present_temperature")
        rb.temperature[sid] = float("nan") if temp is None else float(temp)
        raw_load = s.field(r.data, "present_load")
        rb.load[sid] = (
            float("nan")
            if raw_load is None
            else s.cfg.direction * load_fraction(s.table["present_load"], raw_load)
        )
        hw = s.field(r.data, "hardware_error_status")
        if hw is not None:  # Protocol 2.0: the register; the alert bit just flags it
            names = decode_errors(s.table.protocol, hw)
        else:  # Protocol 1.0: the status packet's error byte
            names = decode_errors(s.table.protocol, r.error)
        if not hw and r.error & ALERT_BIT_P2 and s.table.protocol >= 2:
            names = ("alert",)
        rb.errors[sid] = names
    return rb
