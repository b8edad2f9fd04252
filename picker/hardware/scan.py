"""Who is on a bus: PING every ID at every baud rate and protocol, with model names."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from picker.dynamixel.control_table import UnknownModelError, table_for_model_number
from picker.hardware.bus import DynamixelBus, ServoBusError
from picker.hardware.errors import EchoingPortError
from picker.hardware.ports import SDK_LATENCY_MS


@dataclass(frozen=True)
class FoundServo:
    """A servo that answered a scan."""

    baud: int
    protocol: float
    servo_id: int
    model_number: int
    model: str | None  # None when no control table knows the number


def scan_bus(
    port: str,
    *,
    bauds: Iterable[int] = (1_000_000,),
    protocols: Iterable[float] = (1.0, 2.0),
    ids: Iterable[int] = range(0, 253),
    latency_ms: float = SDK_LATENCY_MS,
) -> list[FoundServo]:
    """PING every ID at every baud and protocol; returns who answered, with model numbers.

    Each silent ID costs one status timeout (about 34 ms at the SDK's latency), so a full
    scan of one baud and protocol takes ~9 s; narrow ``ids`` to go faster.

    Raises:
        EchoingPortError: the port echoes what is sent (a loopback: every ID would seem
            to answer, as model 512).
    """
    found: list[FoundServo] = []
    ids = list(ids)
    for baud in bauds:
        for protocol in protocols:
            bus = DynamixelBus(port, baud, protocol, retries=0, latency_ms=latency_ms)
            bus.open()
            try:
                if bus.echoes():
                    raise EchoingPortError(port)
                for sid in ids:
                    try:
                        number = bus.ping(sid)
                    except ServoBusError:
                        continue
                    try:
                        model: str | None = table_for_model_number(number, protocol).model
                    except UnknownModelError:
                        model = None
                    found.append(FoundServo(baud, protocol, sid, number, model))
            finally:
                bus.close()
    return found
