"""The port under one Dynamixel bus: opening it, recovering it, the retry policy.

:class:`BusPort` holds what every transaction of :class:`picker.hardware.bus.DynamixelBus`
shares: the SDK's port and packet handler, the fault counters, the classification of a
status error byte, and how a failed try is followed by the next.

Late is not lost: on a loaded host (or behind a USB adapter's latency timer) a status packet
can come after the SDK's timeout. After a timeout the bus waits for the late packet (one
more timeout, at most 50 ms) and discards it, and once a retry succeeds it waits again for
a late packet it has not seen, so none is read as the answer to the next instruction (the
protocols carry no sequence number). Each retry doubles the latency allowance (up to 4x);
every retry is logged (``picker.hardware.bus``, WARNING). A servo that does not answer at
all is still named after ``retries`` retries, within about 0.6 s at the SDK's latency.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any, Protocol

from dynamixel_sdk import (
    COMM_PORT_BUSY,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_TX_FAIL,
    PacketHandler,
)

from picker.clock import WallClock
from picker.dynamixel.control_table import decode_errors, decode_status_error_p2
from picker.errors import PickerError
from picker.hardware.errors import PortLostError
from picker.hardware.ports import (
    PORT_FAULTS,
    SDK_LATENCY_MS,
    LatencyPortHandler,
    echoes,
    fault_reason,
    open_port,
)
from picker.hardware.stats import BusStats

#: Communication results worth sending the instruction again for.
RETRYABLE = frozenset({COMM_RX_TIMEOUT, COMM_RX_CORRUPT, COMM_TX_FAIL, COMM_PORT_BUSY})
#: Each retry after a timeout doubles the latency allowance, up to this factor: a host
#: that was busy once is likely busy a little longer (34, 66, 130, 130 ms at the SDK's).
_MAX_LATENCY_FACTOR = 4.0
#: Longest wait for a timed-out try's late status packet [s] (at most one status timeout).
_LATE_WAIT_S = 0.05

log = logging.getLogger("picker.hardware.bus")


class PacketHandlerLike(Protocol):
    """The parts of the SDK's Protocol1/2PacketHandler the driver uses."""

    def getProtocolVersion(self) -> float: ...  # noqa: N802 (SDK names)
    def getTxRxResult(self, result: int) -> str: ...  # noqa: N802
    def getRxPacketError(self, error: int) -> str: ...  # noqa: N802
    def ping(self, port: Any, dxl_id: int) -> tuple[int, int, int]: ...
    def readTxRx(  # noqa: N802
        self, port: Any, dxl_id: int, address: int, length: int
    ) -> tuple[list[int], int, int]: ...
    def readRx(self, port: Any, dxl_id: int, length: int) -> tuple[list[int], int, int]: ...  # noqa: N802
    def writeTxRx(  # noqa: N802
        self, port: Any, dxl_id: int, address: int, length: int, data: list[int]
    ) -> tuple[int, int]: ...
    def bulkReadTx(self, port: Any, *args: Any) -> int: ...  # noqa: N802


class BusPort:
    """The port, packet handler, counters and retry policy of one bus (see the module
    docstring); :class:`picker.hardware.bus.DynamixelBus` adds the instructions."""

    def __init__(
        self,
        port: str,
        baud: int,
        protocol: float,
        *,
        retries: int = 3,
        latency_ms: float = SDK_LATENCY_MS,
        names: Mapping[int, str] | None = None,
    ) -> None:
        if protocol not in (1.0, 2.0):
            raise ValueError(f"protocol must be 1.0 or 2.0, got {protocol}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.port_name = port
        self.baud = int(baud)
        self.protocol = float(protocol)
        self.retries = int(retries)
        self.latency_ms = float(latency_ms)
        self.names = dict(names or {})
        self.stats = BusStats()
        #: The last status error byte each servo sent (alarms on P1, alert bit on P2).
        self.last_error: dict[int, int] = {}
        self.ph: PacketHandlerLike = PacketHandler(self.protocol)
        self.port: LatencyPortHandler | None = None
        #: Set once the port has failed at the OS level; every later use raises it again.
        self.lost: PortLostError | None = None
        self._clock = WallClock()
        #: How long to wait, once this transaction succeeds, for a late answer owed [s].
        self._late_s = 0.0

    # -- port --------------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port (see :func:`picker.hardware.ports.open_port` for the errors); after
        :meth:`close`, a lost port is opened afresh."""
        if self.port is None:
            self.port = open_port(self.port_name, self.baud, latency_ms=self.latency_ms)
            self.lost = None  # a port that came back (re-plugged, emulator restarted)

    @property
    def is_open(self) -> bool:
        return self.port is not None

    def close(self) -> None:
        if self.port is not None:
            try:
                self.port.closePort()
            except PORT_FAULTS:
                pass  # a lost port is closed as far as it can be
            finally:
                self.port = None

    def _port(self) -> LatencyPortHandler:
        if self.lost is not None:
            raise self.lost
        if self.port is None:
            raise PickerError(f"servo bus {self.port_name}: port is not open")
        return self.port

    @contextmanager
    def _os_faults(self, instruction: str) -> Iterator[None]:
        """Turn an OS-level port failure inside the block into :class:`PortLostError`."""
        try:
            yield
        except PORT_FAULTS as e:
            if self.port is not None:
                self.port.is_using = False
            self.lost = PortLostError(self.port_name, fault_reason(e), instruction)
            raise self.lost from e

    def recover(self, *, late_s: float = 0.0) -> bool:
        """Make the port usable after a failed or interrupted transaction.

        The SDK marks the port busy between sending and receiving; an exception or Ctrl-C in
        between leaves it marked. Replies to the failed instruction may still be arriving
        (the rest of a group read, say), so wait until the line has been quiet for 2 ms
        and discard what came, so a retry never takes a stale status packet for its answer.

        Args:
            late_s: after a timeout, how long a late status packet may still take [s]: the
                wait for its first byte (the 2 ms of quiet count from there). Without it
                the wait is at most 50 ms.

        Returns:
            whether anything came (and was discarded).
        """
        port = self._port()
        port.is_using = False
        ser = port.ser
        t0 = last = self._clock.now()
        seen = False
        with self._os_faults("recovery"):
            while True:
                now = self._clock.now()
                if ser.in_waiting:
                    ser.reset_input_buffer()
                    last, seen = now, True
                else:
                    awaiting_late = late_s > 0 and not seen
                    if (now - t0 >= late_s) if awaiting_late else (now - last >= 0.002):
                        break
                if now - t0 >= late_s + 0.05:
                    break
                self._clock.sleep(0.0005)
        return seen

    def _latency(self, attempt: int) -> float:
        """The latency allowance [ms] for try ``attempt`` (0 = the first send)."""
        return self.latency_ms * min(2.0**attempt, _MAX_LATENCY_FACTOR)

    def _retry(self, what: str, text: str, attempt: int, timed_out: bool) -> None:
        """Log retry ``attempt`` (1-based) of ``what``, wait out a late answer, widen the
        status timeout for the next try."""
        port = self._port()
        waited = port.window_ms if timed_out else 0.0
        after = f" after {waited:.0f} ms" if timed_out else ""
        log.warning("%s: %s%s; retry %d of %d", what, text, after, attempt, self.retries)
        self.stats.retries += 1
        # A late answer is waited for and discarded, so the retry gets its own.
        late_s = min(waited / 1000.0, _LATE_WAIT_S)
        if not self.recover(late_s=late_s) and timed_out:
            self._late_s = late_s  # not seen: it may yet come, after the retry's
        port.latency_ms = self._latency(attempt)

    def _begin(self) -> LatencyPortHandler:
        """Start a transaction: the first try's latency allowance, no late answers owed."""
        port = self._port()
        port.latency_ms = self.latency_ms
        self._late_s = 0.0
        return port

    def _settle(self) -> None:
        """After a transaction that succeeded on a retry after a timeout whose late answer
        did not show: it may still be on its way (or have been the one taken, the retry's
        own still coming); wait for it and discard it, so the next instruction cannot take
        it for its own."""
        if self._late_s > 0:
            self.recover(late_s=self._late_s)
            self._late_s = 0.0

    def echoes(self) -> bool:
        """Whether the line sends our own bytes back (a loopback, not a bus): see
        :func:`picker.hardware.ports.echoes`."""
        port = self._port()
        with self._os_faults("echo check"):
            self.recover()
            found = echoes(port.ser, self.protocol, self.latency_ms, self._clock)
        self.recover()
        return found

    # -- status error byte -------------------------------------------------------------------

    def _status_problem(self, error: int) -> tuple[str, str] | None:
        """Classify a status error byte: None (fine, or an alarm), or (kind, text).

        kind is ``"corrupt"`` (the servo saw our packet corrupted: retry) or ``"rejected"``
        (the servo refused the instruction: a bug or a bad value, not retried). Alarms are
        left to the caller, who reads them from :attr:`last_error`.
        """
        if self.protocol < 2:
            names = set(decode_errors(1.0, error))
            if "checksum" in names:
                return "corrupt", self.ph.getRxPacketError(error & 0x10)
            if names & {"range", "instruction"}:
                return "rejected", self.ph.getRxPacketError(error & 0x48)
            return None
        code = decode_status_error_p2(error & 0x7F)
        if not code:
            return None
        text = self.ph.getRxPacketError(error & 0x7F)
        return ("corrupt", text) if code == ("crc",) else ("rejected", text)

    def _count(self, result: int) -> None:
        if result == COMM_RX_TIMEOUT:
            self.stats.timeouts += 1
        elif result == COMM_RX_CORRUPT:
            self.stats.corrupt += 1
        else:
            self.stats.tx_failures += 1
