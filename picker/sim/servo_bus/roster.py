"""The servos of one emulated bus: made from a servo map or given, and checked together."""

from __future__ import annotations

from collections.abc import Sequence

from picker.dynamixel.servo_map import ServoMap
from picker.sim.servo_bus.servo import EmulatedServo, ServoBusEmulatorError


def bus_servos(
    servos: ServoMap | Sequence[EmulatedServo],
    initial_ticks: dict[int, int] | None,
    registers: dict[str, int] | None,
) -> tuple[list[EmulatedServo], float]:
    """The servos of one bus, at their initial positions, and the protocol they share.

    Raises:
        ServoBusEmulatorError: no servos, two protocols, or an ID twice.
    """
    ticks = dict(initial_ticks or {})
    if isinstance(servos, ServoMap):
        servos = [
            EmulatedServo(
                s.id,
                s.model,
                present_ticks=ticks.get(s.id, s.zero_offset_ticks),
                registers=registers,
            )
            for s in servos.servos
        ]
    else:
        for s in servos:
            if s.id in ticks:
                s.write("present_position", ticks[s.id])
                s.write("goal_position", ticks[s.id])
    servos = list(servos)
    if not servos:
        raise ServoBusEmulatorError("no servos to emulate")
    protocols = {s.protocol for s in servos}
    if len(protocols) != 1:
        raise ServoBusEmulatorError(
            f"one bus speaks one protocol; servos use {sorted(protocols)}: "
            + ", ".join(f"ID {s.id} {s.model}" for s in servos)
        )
    ids = [s.id for s in servos]
    if len(set(ids)) != len(ids):
        raise ServoBusEmulatorError(f"duplicate servo IDs in {ids}")
    return servos, protocols.pop()
