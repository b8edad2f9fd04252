"""One Dynamixel bus on the official SDK: retries, fault counts and errors that name the servo.

:class:`DynamixelBus` is one serial bus speaking one protocol, in the style of LeRobot's
motor bus. It wraps the SDK's PortHandler and Protocol1/2PacketHandler, checks every
communication result and every status error byte, retries timeouts and corrupt packets
(``retries``, default 3), counts every fault in :class:`BusStats`, and raises
:class:`ServoBusError` naming the servo, the instruction, the SDK's result text and the
retries made when the budget runs out. The port, the retry policy and the wait for late
status packets are :mod:`picker.hardware.bus_port`'s.

Reading back: Protocol 2.0 uses Sync Read (Bulk Read when the servos' register layouts
differ); Protocol 1.0 has no Sync Read, so Bulk Read. The SDK's group readers drop each
status packet's error byte, which is where Protocol 1.0 reports alarms, so the bus sends
the group's instruction and then receives each servo's status packet with the packet
handler's ``readRx``, which returns it. (dynamixel-sdk 4.1.0's ``GroupBulkRead.txPacket``
also passes an argument Protocol 1.0's ``bulkReadTx`` does not take; the bus builds the
parameters with ``GroupBulkRead`` and calls ``bulkReadTx`` itself.)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
)

from picker.dynamixel.control_table import Register
from picker.errors import servo_label
from picker.hardware.bus_port import RETRYABLE, BusPort
from picker.hardware.errors import PortLostError, ServoBusError, ServoSetupError
from picker.hardware.ports import LatencyPortHandler
from picker.hardware.stats import BusStats, Reply

__all__ = ["BusStats", "DynamixelBus", "PortLostError", "Reply", "ServoBusError", "ServoSetupError"]


class DynamixelBus(BusPort):
    """One serial bus, one protocol: the SDK with retries, fault counts and named errors.

    Args:
        port: serial device (``/dev/ttyUSB0``, a pseudo-terminal).
        baud: bits per second.
        protocol: 1.0 or 2.0.
        retries: how many times a timed-out or corrupt transaction is sent again.
        latency_ms: USB latency allowance in the status timeout (the SDK's is 16 ms).
        names: servo ID -> name, for messages.
    """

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
                if result not in RETRYABLE:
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

        def send() -> tuple[Any, int, int]:
            try:
                return self.ph.ping(self._port(), servo_id)
            except IndexError:
                # The SDK indexes the model number out of the answer it took (P1 reads it
                # in a second transaction): a late status packet without data, taken for
                # that answer, ends there. It is a corrupt answer: retried.
                return 0, COMM_RX_CORRUPT, 0

        saved = self.retries
        if retries is not None:
            self.retries = retries
        try:
            return int(self._transact(servo_id, "PING", send))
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
            if result not in RETRYABLE or attempt >= self.retries:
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
            return ids[0], self.ph.getTxRxResult(result), result in RETRYABLE
        for sid in ids:
            length = sub[sid][1]
            data, result, error = self.ph.readRx(port, sid, length)
            if result != COMM_SUCCESS:
                # The servos after this one share the timeout and may have had their packets
                # consumed while waiting; they are retried rather than counted as faults.
                self._count(result)
                return sid, self.ph.getTxRxResult(result), result in RETRYABLE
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
