"""Faults injected on the emulated bus's status packets: dropped, corrupted, late.

:class:`StatusFaults` decides, for each status packet the servos produce, whether it is
sent, with which bytes and how late. Drop and corrupt are probabilities (a noisy line);
lateness is scheduled (:meth:`StatusFaults.delay_status`): a loaded host, a servo busy
with its EEPROM, a USB adapter's latency timer, the cases that make a driver's status
timeout too tight.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from picker.dynamixel.control_table import ALARM_BITS_P1, HARDWARE_ERROR_BITS_P2
from picker.sim.servo_bus.servo import ServoBusEmulatorError


@dataclass
class _Delay:
    """``seconds`` added to the next ``count`` status packets (of ``servo_id``, or any)."""

    seconds: float
    count: int
    servo_id: int | None


class StatusFaults:
    """Drop, corrupt and delay status packets.

    Args:
        drop: probability that a status packet is not sent.
        corrupt: probability that one bit of a status packet is flipped.
        seed: seed of the random generator behind both.
    """

    def __init__(self, drop: float = 0.0, corrupt: float = 0.0, seed: int = 0) -> None:
        for name, p in (("drop", drop), ("corrupt", corrupt)):
            if not 0.0 <= p <= 1.0:
                raise ServoBusEmulatorError(f"{name} probability must be in [0, 1], got {p}")
        self.drop = drop
        self.corrupt = corrupt
        self._rng = random.Random(seed)
        self._delays: list[_Delay] = []

    def delay_status(self, seconds: float, *, count: int = 1, servo_id: int | None = None) -> None:
        """Answer the next ``count`` instructions (those ``servo_id`` answers, or any that
        get an answer) ``seconds`` late, on top of the return delay: the first status
        packet waits, the rest of a group read follow it at once, as when a busy host or
        an adapter's latency timer holds the line."""
        if not (math.isfinite(seconds) and 0.0 <= seconds <= 10.0):
            raise ServoBusEmulatorError(f"status delay must be in [0, 10] s, got {seconds}")
        if count < 1:
            raise ServoBusEmulatorError(f"status delay count must be >= 1, got {count}")
        self._delays.append(_Delay(float(seconds), int(count), servo_id))

    def lateness(self, servo_ids: list[int]) -> float:
        """Extra delay [s] for the answers of one instruction, from the servos answering
        ``servo_ids`` (consumes one count of the first delay that applies)."""
        for d in self._delays:
            if d.servo_id is None or d.servo_id in servo_ids:
                d.count -= 1
                self._delays = [x for x in self._delays if x.count > 0]
                return d.seconds
        return 0.0

    def apply(self, raw: bytes, stats: dict[str, int]) -> bytes | None:
        """The status packet ``raw`` as it goes out, or None when dropped. Counts
        ``dropped`` and ``corrupted`` in ``stats``."""
        if self.drop and self._rng.random() < self.drop:
            stats["dropped"] += 1
            return None
        if self.corrupt and self._rng.random() < self.corrupt:
            flipped = bytearray(raw)
            flipped[self._rng.randrange(len(raw))] ^= 1 << self._rng.randrange(8)
            raw = bytes(flipped)
            stats["corrupted"] += 1
        return raw


def alarm_names(alarm: str | int, known: tuple[str, ...], protocol: float) -> list[str]:
    """The alarm names of ``alarm``: a name, or bits as the servo reports them (P1: the
    status error byte, P2: Hardware Error Status).

    Raises:
        ServoBusEmulatorError: an unknown name, no bit set, or a bit that is no alarm of
            this protocol (P1's range, checksum and instruction bits are results).
    """
    if isinstance(alarm, str):
        if alarm not in known:
            raise ServoBusEmulatorError(
                f"no alarm {alarm!r} on protocol {protocol}; known: {', '.join(known)}"
            )
        return [alarm]
    bits = ALARM_BITS_P1 if protocol < 2 else HARDWARE_ERROR_BITS_P2
    if not 0 < alarm <= 0xFF:
        raise ServoBusEmulatorError(f"alarm bits must be in 0x01..0xFF, got {alarm:#x}")
    names = [bits.get(b, "") for b in range(8) if alarm >> b & 1]
    if not all(n in known for n in names):
        raise ServoBusEmulatorError(
            f"alarm bits {alarm:#04x}: not all alarms on protocol {protocol} "
            f"({', '.join(f'{1 << b:#04x} {n}' for b, n in sorted(bits.items()) if n in known)})"
        )
    return names
