"""One Dynamixel bus on the official SDK: retries, fault counts and errors that name the servo.

:class:`DynamixelBus` is one serial bus speaking one protocol, in the style of LeRobot's
motor bus. It wraps the SDK's PortHandler and Protocol1/2PacketHandler, checks every
communication result and every status error byte, retries timeouts and corrupt packets
(``retries``, default 3), counts every fault in :class:`BusStats`, and raises
:class:`ServoBusError` naming the servo, the instruction, the SDK's result text and the
retries made when the budget runs out.

Late is not lost: on a loaded host (or behind a USB adapter's latency timer) a status packet
can come after the SDK's timeout. After a timeout the bus waits for the late packet (one
more timeout, at most 50 ms) and discards it, and once a retry succeeds it waits again for
a late packet it has not seen, so none is read as the answer to the next instruction (the
protocols carry no sequence number). Each retry doubles the latency allowance (up to 4x);
every retry is logged (``picker.hardware.bus``, WARNING). A servo that does not answer at
all is still named after ``retries`` retries, within about 0.6 s at the SDK's latency.

Reading back: Protocol 2.0 uses Sync Read (Bulk Read when the servos' register layouts
differ); Protocol 1.0 has no Sync Read, so Bulk Read. The SDK's group readers drop each
status packet's error byte, which is where Protocol 1.0 reports alarms, so the bus sends
the group's instruction and then receives each servo's status packet with the packet
handler's ``readRx``, which returns it. (dynamixel-sdk 4.1.0's ``GroupBulkRead.txPacket``
also passes an argument Protocol 1.0's ``bulkReadTx`` does not take; the bus builds the
parameters with ``GroupBulkRead`` and calls ``bulkReadTx`` itself.)
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, Protocol

from dynamixel_sdk import (
    COMM_PORT_BUSY,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    COMM_TX_FAIL,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
)

from picker.clock import WallClock
from picker.dynamixel.control_table import Register, decode_errors, decode_status_error_p2
from picker.errors import PickerError, servo_label
from picker.hardware.errors import PortLostError, ServoBusError, ServoSetupError
from picker.hardware.ports import (
    PORT_FAULTS,
    SDK_LATENCY_MS,
    LatencyPortHandler,
    echoes,
    fault_reason,
    open_port,
)
from picker.hardware.stats import BusStats, Reply

__all__ = ["BusStats", "DynamixelBus", "PortLostError", "Reply", "ServoBusError", "ServoSetupError"]

#: Communication results worth sending the instruction again for.
_RETRYABLE = frozenset({COMM_RX_TIMEOUT, COMM_RX_CORRUPT, COMM_TX_FAIL, COMM_PORT_BUSY})
#: Each retry after a timeout doubles the latency allowance, up to this factor: a host
#: that was busy once is likely busy a little longer (34, 66, 130, 130 ms at the SDK's).
_MAX_LATENCY_FACTOR = 4.0
#: Longest wait for a timed-out try's late status packet [s] (at most one status timeout).
_LATE_WAIT_S = 0.05

log = logging.getLogger("picker.hardware.bus")


class _PacketHandler(Protocol):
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


class DynamixelBus:
    """One serial bus, one protocol: the SDK with retries, fault counts and named errors.

    Args:
        port: serial device (``/dev/ttyUSB0``, a pseudo-terminal).
        baud: bits per second.
        protocol: 1.0 or 2.0.
        retries: how many times a timed-out or corrupt transaction is sent again.
        latency_ms: USB latency allowance in the status timeout (the SDK's is 16 ms).
        names: servo ID -> name, for messages.
    """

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
        self.ph: _PacketHandler = PacketHandler(self.protocol)
        self.port: LatencyPortHandler | None = None
        #: Set once the port has failed at the OS level; every later use raises it again.
        self.lost: PortLostError | None = None
        self._clock = WallClock()
        #: How long to wait, once this transaction succeeds, for a late answer owed [s].
        self._late_s = 0.0

    # -- port --------------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port (see :func:`picker.hardware.ports.open_port` for the errors)."""
        if self.port is None:
            self.port = open_port(self.port_name, self.baud, latency_ms=self.latency_ms)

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

    # -- single-servo transactions -----------------------------------------------------------

    def _transact(
        self, servo_id: int, instruction: str, send: Callable[[], tuple[Any, int, int]]
    ) -> Any:
        """Run ``send`` (returns payload, result, error) with retries; return the payload."""
        self._begin()
        text = ""
        attempt = 0
        while True:
            self.stats.transactions += 1
            with self._os_faults(instruction):
                payload, result, error = send()
            timed_out = result == COMM_RX_TIMEOUT
            if result == COMM_SUCCESS:
                self.last_error[servo_id] = error
                problem = self._status_problem(error)
                if problem is None:
                    self._settle()
                    return payload
                kind, text = problem
                if kind == "rejected":
                    self.stats.rejected += 1
                    self.stats.failures += 1
                    raise ServoBusError((servo_id,), instruction, text, attempt, self.names)
                self.stats.corrupt += 1
            else:
                self._count(result)
                text = self.ph.getTxRxResult(result)
                if result not in _RETRYABLE:
                    break
            if attempt >= self.retries:
                break
            attempt += 1
            self._retry(
                f"servo {servo_label(servo_id, self.names)}: {instruction}",
                text,
                attempt,
                timed_out,
            )
        self.stats.failures += 1
        raise ServoBusError((servo_id,), instruction, text, attempt, self.names)

    def ping(self, servo_id: int, *, retries: int | None = None) -> int:
        """PING a servo; returns its model number.

        Args:
            retries: override the bus's retry budget (a scan uses 0).

        Raises:
            ServoBusError: no (valid) answer.
        """
        saved = self.retries
        if retries is not None:
            self.retries = retries
        try:
            return int(
                self._transact(servo_id, "PING", lambda: self.ph.ping(self._port(), servo_id))
            )
        finally:
            self.retries = saved

    def read(self, servo_id: int, reg: Register) -> int:
        """READ one register; returns its value (signed where the table says so)."""

        def send() -> tuple[Any, int, int]:
            data, result, error = self.ph.readTxRx(self._port(), servo_id, reg.addr, reg.size)
            if result == COMM_SUCCESS and len(data) != reg.size:
                # Another instruction's status packet (a stale one): never decode it as ours.
                return data, COMM_RX_CORRUPT, error
            return data, result, error

        data = self._transact(servo_id, f"READ {reg.name}", send)
        return reg.decode(bytes(data))

    def write(self, servo_id: int, reg: Register, value: int) -> None:
        """WRITE one register and wait for the servo's status packet."""
        if not reg.writable:
            raise ValueError(f"register {reg.name} is read-only")
        data = list(reg.encode(value))

        def send() -> tuple[Any, int, int]:
            result, error = self.ph.writeTxRx(self._port(), servo_id, reg.addr, reg.size, data)
            return None, result, error

        self._transact(servo_id, f"WRITE {reg.name}={int(value)}", send)

    # -- group transactions ------------------------------------------------------------------

    def sync_write(self, reg: Register, values: Mapping[int, int]) -> None:
        """One SYNC_WRITE of ``reg`` to every servo in ``values`` (no status packets).

        Only a failed send can be detected here; see :class:`picker.hardware.arm.DynamixelArm` for
        how lost broadcast writes are caught by reading the goal back.
        """
        port = self._begin()
        group = GroupSyncWrite(port, self.ph, reg.addr, reg.size)
        for sid, v in values.items():
            if not group.addParam(sid, list(reg.encode(v))):
                raise ValueError(f"SYNC_WRITE {reg.name}: SDK refused servo {sid}'s data")
        attempt = 0
        while True:
            self.stats.transactions += 1
            with self._os_faults(f"SYNC_WRITE {reg.name}"):
                result = group.txPacket()
            if result == COMM_SUCCESS:
                return
            self._count(result)
            if result not in _RETRYABLE or attempt >= self.retries:
                self.stats.failures += 1
                raise ServoBusError(
                    tuple(values),
                    f"SYNC_WRITE {reg.name}",
                    self.ph.getTxRxResult(result),
                    attempt,
                    self.names,
                )
            attempt += 1
            self._retry(f"SYNC_WRITE {reg.name}", self.ph.getTxRxResult(result), attempt, False)

    def count_lost_write(self, servo_ids: Sequence[int], reg: Register, attempt: int) -> None:
        """Count a Sync Write that reading back showed lost; raise once ``attempt`` has used
        up the retries (the caller sends it again otherwise).

        Raises:
            ServoBusError: naming the servos whose goal reads back different.
        """
        self.stats.lost_writes += 1
        if attempt >= self.retries:
            self.stats.failures += 1
            raise ServoBusError(
                servo_ids,
                f"SYNC_WRITE {reg.name}",
                f"{reg.name} reads back different from the one sent (write lost)",
                attempt,
                self.names,
            )
        self.stats.retries += 1

    def read_spans(self, spans: Mapping[int, tuple[int, int]]) -> dict[int, Reply]:
        """Read ``(start, length)`` bytes from each servo in one group instruction.

        Sync Read when every servo's span is the same (Protocol 2.0), else Bulk Read. Servos
        whose status packet timed out or came corrupt are read again, in a new group of just
        them, up to ``retries`` times.

        Returns:
            servo ID -> :class:`Reply` for every servo in ``spans``.

        Raises:
            ServoBusError: naming the servos still unread when the retries ran out.
        """
        port = self._begin()
        pending = list(spans)
        out: dict[int, Reply] = {}
        attempt = 0
        while True:
            timeouts = self.stats.timeouts
            with self._os_faults(self._group_name(spans)):
                failed, text, retryable = self._read_group_once(port, pending, spans, out)
            if failed is None:
                self._settle()
                return out
            # Retry the failed servo last, so the servos after it (whose packets may have been
            # swallowed while waiting for it) are read before it can time out again.
            pending = [sid for sid in pending if sid not in out and sid != failed] + [failed]
            if not retryable or attempt >= self.retries:
                self.stats.failures += 1
                raise ServoBusError([failed], self._group_name(spans), text, attempt, self.names)
            attempt += 1
            what = f"servo {servo_label(failed, self.names)}: {self._group_name(spans)}"
            self._retry(what, text, attempt, self.stats.timeouts > timeouts)

    def _group_name(self, spans: Mapping[int, tuple[int, int]]) -> str:
        uniform = len(set(spans.values())) == 1
        return "SYNC_READ" if self.protocol >= 2 and uniform else "BULK_READ"

    def _read_group_once(
        self,
        port: LatencyPortHandler,
        ids: list[int],
        spans: Mapping[int, tuple[int, int]],
        out: dict[int, Reply],
    ) -> tuple[int | None, str, bool]:
        """One group read of ``ids``; fills ``out``; returns (first failed ID, text, retry?)."""
        self.stats.transactions += 1
        sub = {sid: spans[sid] for sid in ids}
        if self._group_name(sub) == "SYNC_READ":
            start, length = next(iter(sub.values()))
            sync = GroupSyncRead(port, self.ph, start, length)
            for sid in ids:
                if not sync.addParam(sid):
                    raise ValueError(f"SYNC_READ: SDK refused servo {sid} (listed twice?)")
            result = sync.txPacket()
        else:
            bulk = GroupBulkRead(port, self.ph)
            for sid, (start, length) in sub.items():
                if not bulk.addParam(sid, start, length):
                    raise ValueError(f"BULK_READ: SDK refused servo {sid} (listed twice?)")
            bulk.makeParam()
            if self.protocol < 2:
                # GroupBulkRead.txPacket passes P2's extra fast_option to P1's bulkReadTx.
                result = self.ph.bulkReadTx(port, bulk.param, len(bulk.param))
            else:
                result = bulk.txPacket()
        if result != COMM_SUCCESS:
            port.is_using = False
            self._count(result)
            return ids[0], self.ph.getTxRxResult(result), result in _RETRYABLE
        for sid in ids:
            length = sub[sid][1]
            data, result, error = self.ph.readRx(port, sid, length)
            if result != COMM_SUCCESS:
                # The servos after this one share the timeout and may have had their packets
                # consumed while waiting; they are retried rather than counted as faults.
                self._count(result)
                return sid, self.ph.getTxRxResult(result), result in _RETRYABLE
            self.last_error[sid] = error
            problem = self._status_problem(error)
            if problem is not None:
                kind, text = problem
                if kind == "rejected":
                    self.stats.rejected += 1
                    return sid, text, False
                self.stats.corrupt += 1
                return sid, text, True
            if len(data) != length:
                self.stats.corrupt += 1
                return sid, f"status packet carried {len(data)} of {length} bytes", True
            out[sid] = Reply(bytes(data), error)
        return None, "", True
