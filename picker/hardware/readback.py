"""What the driver reads from every servo each cycle, how it decodes it, what it reports.

One group read per cycle fetches, from each servo, the span of its control table from the
lowest to the highest register in :data:`READBACK_REGISTERS` (those the model has): on the
MX-28 (Protocol 1.0) addresses 30..46, goal position to the moving flag, 17 bytes. Alarms
come with every status packet: Protocol 1.0 carries them in its error byte; Protocol 2.0
sets only the alert bit there, and the Hardware Error Status register (address 70, far
below the rest of the span at 116..146, 31 bytes) is read on its own when that bit is set,
so a fault-free cycle does not carry the 46 bytes between. ``status()`` reads
:data:`STATUS_REGISTERS`, the same plus ``torque_enable`` and Hardware Error Status. The
span is decoded by register name from the model's control table, so no model is special
here; loads become signed fractions through :mod:`picker.dynamixel.units`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from picker.dynamixel.control_table import (
    ALERT_BIT_P2,
    ControlTable,
    Register,
    control_table,
    decode_errors,
)
from picker.dynamixel.servo_map import GripperServo, JointServo
from picker.dynamixel.units import load_fraction
from picker.hardware.bus import Reply
from picker.interfaces import ArmStatus, GripperState, ServoStatus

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
    "moving",
)
#: Registers ``status()`` reads: the cycle's, whether torque is on, the P2 error register.
STATUS_REGISTERS = (*READBACK_REGISTERS, "torque_enable", "hardware_error_status")


@dataclass
class ServoLayout:
    """A configured servo with its control table and the span the cycle reads."""

    cfg: JointServo
    table: ControlTable
    span: tuple[int, int]  # (start address, length)
    #: Register name -> (offset in the span, register), for those within it.
    fields: dict[str, tuple[int, Register]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        start, length = self.span
        self.fields = {
            r.name: (r.addr - start, r)
            for r in self.table.registers.values()
            if start <= r.addr and r.end <= start + length
        }

    @classmethod
    def of(cls, cfg: JointServo, registers: tuple[str, ...] = READBACK_REGISTERS) -> ServoLayout:
        """The layout of ``cfg``'s model, spanning the ``registers`` it has."""
        table = control_table(cfg.model)
        regs = [table[n] for n in registers if table.has(n)]
        start = min(r.addr for r in regs)
        return cls(cfg, table, (start, max(r.end for r in regs) - start))

    def span_has(self, name: str) -> bool:
        """Whether register ``name`` lies within the span read."""
        return name in self.fields

    def field(self, data: bytes, name: str) -> int | None:
        """Register ``name`` decoded from a reply to the span; None if the span lacks it."""
        hit = self.fields.get(name)
        if hit is None:
            return None
        off, reg = hit
        return reg.decode(data[off : off + reg.size])


@dataclass
class Readback:
    """What one cycle read from each servo (ticks; load as a fraction; degC)."""

    ticks: dict[int, int] = field(default_factory=dict)
    goal: dict[int, int] = field(default_factory=dict)
    load: dict[int, float] = field(default_factory=dict)
    temperature: dict[int, float] = field(default_factory=dict)
    errors: dict[int, tuple[str, ...]] = field(default_factory=dict)
    moving: dict[int, bool] = field(default_factory=dict)
    torque: dict[int, bool] = field(default_factory=dict)  # where the span holds it

    def alarms(self) -> dict[int, tuple[str, ...]]:
        """Servo ID -> the alarms among its errors, for the servos that have any."""
        out = {}
        for sid, names in self.errors.items():
            hit = tuple(n for n in names if n in ALARMS)
            if hit:
                out[sid] = hit
        return out


def decode_readback(
    servos: Mapping[int, ServoLayout],
    replies: Mapping[int, Reply],
    read_register: Callable[[int, str], int] | None = None,
) -> Readback:
    """Decode every servo's reply to its span (loads in each joint's sense).

    Args:
        read_register: ``(servo ID, register name) -> value``, a READ now; asked for the
            Hardware Error Status of a Protocol 2.0 servo whose status packet carries the
            alert bit when the span does not hold the register.
    """
    rb = Readback()
    for sid, s in servos.items():
        r = replies[sid]
        rb.ticks[sid] = s.field(r.data, "present_position") or 0
        rb.goal[sid] = s.field(r.data, "goal_position") or 0
        moving = s.field(r.data, "moving")
        # Without the register: still on its way while more than a tick from the goal.
        rb.moving[sid] = abs(rb.ticks[sid] - rb.goal[sid]) > 1 if moving is None else moving == 1
        torque = s.field(r.data, "torque_enable")
        if torque is not None:
            rb.torque[sid] = torque == 1
        temp = s.field(r.data, "present_temperature")
        rb.temperature[sid] = float("nan") if temp is None else float(temp)
        raw_load = s.field(r.data, "present_load")
        rb.load[sid] = (
            float("nan")
            if raw_load is None
            else s.cfg.direction * load_fraction(s.table["present_load"], raw_load)
        )
        rb.errors[sid] = _errors(sid, s, r, read_register)
    return rb


def _errors(
    sid: int, s: ServoLayout, r: Reply, read_register: Callable[[int, str], int] | None
) -> tuple[str, ...]:
    if s.table.protocol < 2:  # Protocol 1.0: the status packet's error byte
        return decode_errors(1.0, r.error)
    alert = bool(r.error & ALERT_BIT_P2)  # Protocol 2.0: the alert bit flags the register
    if s.span_has("hardware_error_status"):
        hw = s.field(r.data, "hardware_error_status") or 0
    elif alert and read_register is not None and s.table.has("hardware_error_status"):
        hw = read_register(sid, "hardware_error_status")
    else:
        hw = 0
    names = decode_errors(2.0, hw)
    return names or (("alert",) if alert else ())


def servo_statuses(
    servos: Mapping[int, ServoLayout], rb: Readback, torque_enabled: bool
) -> ArmStatus:
    """The :class:`ArmStatus` of one read-back (torque per servo where it was read)."""
    out = [
        ServoStatus(
            servo_id=sid,
            name=s.cfg.name,
            position=s.cfg.ticks_to_rad(rb.ticks[sid]),
            temperature_c=rb.temperature[sid],
            load=rb.load[sid],
            errors=rb.errors[sid],
            torque_enabled=rb.torque.get(sid),
        )
        for sid, s in servos.items()
    ]
    return ArmStatus(servos=out, torque_enabled=torque_enabled)


def gripper_state(g: GripperServo, rb: Readback, goal_ticks: int) -> GripperState:
    """The gripper as its servo reads: opening [m], squeeze, commanded opening, moving.

    The load is signed so that > 0 means the fingers press closed, whichever way the
    servo turns to close (``closed_ticks`` below or above ``open_ticks``).
    """
    closing = 1.0 if g.closed_ticks > g.open_ticks else -1.0
    # rb.load is in the joint's sense (direction applied); undo it for the horn's.
    horn_load = rb.load[g.id] * g.direction
    return GripperState(
        opening=g.ticks_to_opening(rb.ticks[g.id]),
        load=closing * horn_load,
        goal=g.ticks_to_opening(goal_ticks),
        moving=rb.moving[g.id],
    )
