"""Register values in SI units: the one place that converts a control table's counts.

Each register's ``unit`` string in the control tables (``"0.229 rpm"``, ``"0.1 %, bit 10 =
CW"``) says what one count is worth; this module turns counts into SI values (rad/s,
rad/s^2, fractions) and back, so neither the driver nor the emulator carries a scale factor
of its own. Positions are not handled here: ticks <-> radians depend on the joint's zero
offset and direction, and live in :class:`picker.dynamixel.servo_map.JointServo`.

Two sign conventions occur: Protocol 2.0 tables mark signed registers (two's complement);
Protocol 1.0 speeds and loads are sign-magnitude, the magnitude in bits 0..9 and bit 10 set
for clockwise (the unit string says ``bit 10 = CW``).

    >>> from picker.dynamixel.control_table import control_table
    >>> round(to_si(control_table("MX-28(2.0)")["profile_velocity"], 100), 4)  # rad/s
    2.3981
    >>> to_si(control_table("MX-28")["present_load"], 1024 + 250)  # 25 % clockwise
    -0.25
    >>> from_si(control_table("MX-28")["present_load"], -0.25)
    1274
"""

from __future__ import annotations

import math
import re
from functools import cache

from picker.dynamixel.control_table import Register

#: SI value of one unit named in the control tables' ``unit`` strings.
UNITS_SI: dict[str, float] = {
    "rpm": 2 * math.pi / 60.0,  # rad/s
    "rev/min^2": 2 * math.pi / 3600.0,  # rad/s^2
    "deg/s^2": math.pi / 180.0,  # rad/s^2
    "%": 0.01,  # fraction
    "mA": 1e-3,  # A
    "V": 1.0,
    "degC": 1.0,
    "us": 1e-6,  # s
    "ms": 1e-3,  # s
}

#: Sign-magnitude registers (Protocol 1.0): the magnitude's bits and the direction bit.
_MAGNITUDE_MASK = 0x3FF
_CW_BIT = 0x400

_UNIT_RE = re.compile(r"\s*([0-9.]*)\s*([^,\s]+)")


def unit_si(reg: Register) -> float:
    """SI value of one count of ``reg``, from its unit string (``"0.229 rpm"``).

    Raises:
        ValueError: the table gives no unit, or one not in :data:`UNITS_SI`.
    """
    return _unit_scale(reg.name, reg.unit or "")


@cache  # parsed once per unit string: the emulator converts every motion step
def _unit_scale(name: str, unit: str) -> float:
    m = _UNIT_RE.match(unit)
    if not m or m.group(2) not in UNITS_SI:
        raise ValueError(
            f"register {name}: unit {unit!r} is not '<x> <unit>' with a unit in {sorted(UNITS_SI)}"
        )
    return float(m.group(1) or 1.0) * UNITS_SI[m.group(2)]


def sign_magnitude(reg: Register) -> bool:
    """Whether ``reg`` is a Protocol 1.0 sign-magnitude value (bit 10 = clockwise)."""
    return not reg.signed and "bit 10" in (reg.unit or "")


def to_si(reg: Register, raw: int) -> float:
    """The SI value of a raw register value (signed as the register's convention says)."""
    scale = unit_si(reg)
    if sign_magnitude(reg):
        magnitude = raw & _MAGNITUDE_MASK
        return (-magnitude if raw & _CW_BIT else magnitude) * scale
    return raw * scale


def from_si(reg: Register, value: float) -> int:
    """The raw register value nearest to ``value`` [SI], saturated to what it can hold."""
    counts = round(value / unit_si(reg))
    if sign_magnitude(reg):
        magnitude = min(abs(counts), _MAGNITUDE_MASK)
        return magnitude | (_CW_BIT if counts < 0 and magnitude else 0)
    bits = 8 * reg.size
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if reg.signed else (0, (1 << bits) - 1)
    return min(max(counts, lo), hi)


def limit_counts(reg: Register, value: float) -> int:
    """Counts for a limit register (velocity, acceleration): rounded down, so the servo never
    exceeds ``value`` [SI], and at least 1, since 0 means "no limit" in these registers."""
    return max(1, math.floor(value / unit_si(reg) + 1e-9))


def load_fraction(reg: Register, raw: int) -> float:
    """Present load as a signed fraction of maximum torque (> 0 counter-clockwise)."""
    return to_si(reg, raw)
