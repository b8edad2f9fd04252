"""The Dynamixel arm over serial: the ``Arm`` interface on the official dynamixel-sdk.

Two layers, in the style of LeRobot's motor bus:

* :class:`DynamixelBus` is one serial bus speaking one protocol. It wraps the SDK's
  PortHandler and Protocol1/2PacketHandler, checks every communication result and every
  status error byte, retries timeouts and corrupt packets (``retries``, default 3), counts
  every fault in :class:`BusStats`, and raises :class:`ServoBusError` naming the servo, the
  instruction, the SDK's result text and the retries made when the budget runs out.
* :class:`DynamixelArm` maps the servo map's joints onto the bus: radians <-> ticks with each
  joint's direction and zero offset, per-model registers from
  :func:`picker.dynamixel.control_table.control_table` (no model branches here), a safe start
  (ping and model check of every servo; present position written as goal before torque is
  enabled), one Sync Write of all goals per cycle, and a read-back of present position, load,
  temperature and hardware error status every cycle. Alarms raise :class:`ServoAlarm` and stop
  the arm as the servo map's ``on_stop`` says.

Reading back: Protocol 2.0 uses Sync Read (Bulk Read when the servos' register layouts
differ); Protocol 1.0 has no Sync Read, so Bulk Read. The SDK's group readers drop each
status packet's error byte, which is where Protocol 1.0 reports alarms, so the driver sends
the group's instruction and then receives each servo's status packet with the packet
handler's ``readRx``, which returns it. (dynamixel-sdk 4.1.0's ``GroupBulkRead.txPacket``
also passes an argument Protocol 1.0's ``bulkReadTx`` does not take; the driver builds the
parameters with ``GroupBulkRead`` and calls ``bulkReadTx`` itself.)

Lost broadcast writes: a Sync Write has no status packet, so a dropped or corrupted one is
invisible on the wire. The read-back span includes ``goal_position``; when a servo's goal
differs from the one just sent the write is counted as lost and sent again.

Never jumping: at enable, before torque, each servo's own motion profile is set from the
servo map: velocity limit (``profile_velocity``; ``moving_speed`` on Protocol 1.0) from the
joint's ``max_velocity`` and acceleration (``profile_acceleration``; ``goal_acceleration``)
from its ``max_acceleration``, the registers found in the model's control table. Any goal is
then approached at most that fast, in firmware, even if the host stalls or dies mid-move; and
one ``command_positions(q)`` moves the arm all the way to ``q``, as the simulated arm's does,
so the task code behaves the same on both. Every command is clamped to the joint limits. A
host-side step limit is available as well (``max_step_dt``: each command at most
``max_velocity * min(dt, max_step_dt)`` from the previous one, ``dt`` the clock time since
it); with it the caller must command every cycle to get anywhere, so it is off by default.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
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
from numpy.typing import NDArray

from picker.clock import WallClock
from picker.dynamixel.control_table import (
    ALERT_BIT_P2,
    ControlTable,
    Register,
    UnknownModelError,
    control_table,
    decode_errors,
    decode_status_error_p2,
    table_for_model_number,
)
from picker.dynamixel.servo_map import JointServo, ServoMap
from picker.errors import ConfigError, PickerError
from picker.hardware.ports import SDK_LATENCY_MS, LatencyPortHandler, open_port
from picker.interfaces import ArmStatus, Clock, ServoStatus

#: Alarm names that stop the arm (hardware faults, as opposed to rejected instructions).
ALARMS = frozenset(
    {"input_voltage", "angle_limit", "overheating", "overload", "electrical_shock", "encoder"}
)

#: Communication results worth sending the instruction again for.
_RETRYABLE = frozenset({COMM_RX_TIMEOUT, COMM_RX_CORRUPT, COMM_TX_FAIL, COMM_PORT_BUSY})

#: Registers that shape a servo's own motion towards its goal, in order of preference.
_VELOCITY_LIMIT_REGISTERS = ("profile_velocity", "moving_speed")
_ACCELERATION_LIMIT_REGISTERS = ("profile_acceleration", "goal_acceleration")

#: SI value of one unit named in the control tables' ``unit`` strings.
_UNITS_SI = {
    "rpm": 2 * math.pi / 60.0,  # rad/s
    "rev/min^2": 2 * math.pi / 3600.0,  # rad/s^2
    "deg/s^2": math.pi / 180.0,  # rad/s^2
    "%": 0.01,  # fraction
}

#: Registers read back every cycle (those a model has; hardware_error_status is P2 only).
_READBACK_REGISTERS = (
    "goal_position",
    "present_position",
    "present_load",
    "present_temperature",
    "hardware_error_status",
)


class ServoBusError(PickerError):
    """A bus transaction failed after its retries, or a servo rejected an instruction.

    Attributes:
        servo_ids: the servos that did not answer correctly (first one also as ``servo_id``).
        instruction: what was sent, e.g. ``"READ present_position"``, ``"BULK_READ"``.
        result: the SDK's text (``getTxRxResult`` / ``getRxPacketError``).
        retries: how many times the instruction was sent again.
    """

    def __init__(
        self,
        servo_ids: Sequence[int],
        instruction: str,
        result: str,
        retries: int,
        names: Mapping[int, str] | None = None,
    ) -> None:
        self.servo_ids = tuple(servo_ids)
        self.servo_id = self.servo_ids[0] if self.servo_ids else None
        self.instruction = instruction
        self.result = result
        self.retries = retries
        who = ", ".join(_who(i, names) for i in self.servo_ids) or "bus"
        super().__init__(
            f"servo {who}: {instruction} failed after {retries} "
            f"retr{'y' if retries == 1 else 'ies'}: {result}"
        )


class ServoAlarm(PickerError):
    """One or more servos raised a hardware alarm; the arm has been stopped.

    Attributes:
        alarms: servo ID -> alarm names (``("overload",)``).
    """

    def __init__(self, alarms: Mapping[int, tuple[str, ...]], names: Mapping[int, str]) -> None:
        self.alarms = dict(alarms)
        self.servo_ids = tuple(self.alarms)
        parts = [f"servo {_who(i, names)}: {', '.join(a)}" for i, a in self.alarms.items()]
        super().__init__("servo alarm, arm stopped: " + "; ".join(parts))


class ServoSetupError(PickerError):
    """Configured servos are missing or are another model; nothing was moved.

    Attributes:
        missing: servo ID -> why (the SDK's result text).
        wrong_model: servo ID -> (model number found, model number expected).
    """

    def __init__(
        self,
        port: str,
        missing: Mapping[int, str],
        wrong_model: Mapping[int, tuple[int, int]],
        names: Mapping[int, str],
    ) -> None:
        self.missing = dict(missing)
        self.wrong_model = dict(wrong_model)
        lines = []
        if self.missing:
            lines.append(
                "not answering: " + ", ".join(_who(i, names) for i in sorted(self.missing))
            )
        for i, (found, want) in sorted(self.wrong_model.items()):
            lines.append(f"servo {_who(i, names)} is model number {found}, expected {want}")
        super().__init__(f"servo bus on {port}: " + "; ".join(lines) + " (nothing was moved)")


def _who(servo_id: int, names: Mapping[int, str] | None) -> str:
    name = names.get(servo_id) if names else None
    return f"{servo_id} ({name})" if name else str(servo_id)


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


@dataclass
class BusStats:
    """Counts of what happened on the bus since it was opened.

    ``retries`` counts instructions sent again; the fault counters count each failed
    attempt by its cause; ``failures`` counts operations that ran out of retries.
    """

    transactions: int = 0
    retries: int = 0
    timeouts: int = 0
    corrupt: int = 0
    tx_failures: int = 0
    lost_writes: int = 0
    rejected: int = 0
    failures: int = 0

    @property
    def faults(self) -> int:
        """Every detected fault: timeouts, corrupt packets, failed sends and lost writes."""
        return self.timeouts + self.corrupt + self.tx_failures + self.lost_writes

    def as_dict(self) -> dict[str, int]:
        return {
            "transactions": self.transactions,
            "retries": self.retries,
            "timeouts": self.timeouts,
            "corrupt": self.corrupt,
            "tx_failures": self.tx_failures,
            "lost_writes": self.lost_writes,
            "rejected": self.rejected,
            "failures": self.failures,
        }


@dataclass(frozen=True)
class Reply:
    """One servo's status packet from a group read: its data bytes and its error byte."""

    data: bytes
    error: int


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
        self._clock = WallClock()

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
            finally:
                self.port = None

    def _port(self) -> LatencyPortHandler:
        if self.port is None:
            raise PickerError(f"servo bus {self.port_name}: port is not open")
        return self.port

    def recover(self) -> None:
        """Make the port usable after a failed or interrupted transaction.

        The SDK marks the port busy between sending and receiving; an exception or Ctrl-C in
        between leaves it marked. Replies to the failed instruction may still be arriving
        (the rest of a group read, say), so wait until the line has been quiet for 2 ms
        (at most 50 ms) and discard what came, so a retry never takes a stale status packet
        for its answer.
        """
        port = self._port()
        port.is_using = False
        ser = port.ser
        t0 = last = self._clock.now()
        while True:
            now = self._clock.now()
            if ser.in_waiting:
                ser.reset_input_buffer()
                last = now
            elif now - last >= 0.002 or now - t0 >= 0.05:
                break
            self._clock.sleep(0.0005)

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
        self._port()
        text = ""
        attempt = 0
        while True:
            self.stats.transactions += 1
            payload, result, error = send()
            if result == COMM_SUCCESS:
                self.last_error[servo_id] = error
                problem = self._status_problem(error)
                if problem is None:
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
            self.stats.retries += 1
            self.recover()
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
            return self.ph.readTxRx(self._port(), servo_id, reg.addr, reg.size)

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

        Only a failed send can be detected here; see :meth:`DynamixelArm` for how lost
        broadcast writes are caught by reading the goal back.
        """
        port = self._port()
        group = GroupSyncWrite(port, self.ph, reg.addr, reg.size)
        for sid, v in values.items():
            if not group.addParam(sid, list(reg.encode(v))):
                raise ValueError(f"SYNC_WRITE {reg.name}: SDK refused servo {sid}'s data")
        attempt = 0
        while True:
            self.stats.transactions += 1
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
            self.stats.retries += 1
            self.recover()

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
        port = self._port()
        pending = list(spans)
        out: dict[int, Reply] = {}
        attempt = 0
        while True:
            failed, text, retryable = self._read_group_once(port, pending, spans, out)
            if failed is None:
                return out
            # Retry the failed servo last, so the servos after it (whose packets may have been
            # swallowed while waiting for it) are read before it can time out again.
            pending = [sid for sid in pending if sid not in out and sid != failed] + [failed]
            if not retryable or attempt >= self.retries:
                self.stats.failures += 1
                raise ServoBusError([failed], self._group_name(spans), text, attempt, self.names)
            attempt += 1
            self.stats.retries += 1
            self.recover()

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
    """
    found: list[FoundServo] = []
    ids = list(ids)
    for baud in bauds:
        for protocol in protocols:
            bus = DynamixelBus(port, baud, protocol, retries=0, latency_ms=latency_ms)
            bus.open()
            try:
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


def _unit_si(reg: Register) -> float:
    """SI value of one count of a register, from its unit string (``"0.229 rpm"``).

    Raises:
        ValueError: the table gives no unit, or one not in :data:`_UNITS_SI`.
    """
    m = re.match(r"\s*([0-9.]+)\s*([^,\s]+)", reg.unit or "")
    if not m or m.group(2) not in _UNITS_SI:
        raise ValueError(
            f"register {reg.name}: unit {reg.unit!r} is not '<x> <unit>' with a unit in "
            f"{sorted(_UNITS_SI)}"
        )
    return float(m.group(1)) * _UNITS_SI[m.group(2)]


def _load_fraction(reg: Register, raw: int) -> float:
    """Present load as a signed fraction of maximum torque.

    Protocol 2.0 tables mark the register signed (two's complement); Protocol 1.0's is
    sign-magnitude, magnitude in bits 0..9 and bit 10 set for clockwise.
    """
    scale = _unit_si(reg)
    if reg.signed:
        return raw * scale
    magnitude = raw & 0x3FF
    return (-magnitude if raw & 0x400 else magnitude) * scale


@dataclass
class _Servo:
    """A configured servo with its control table and the span the cycle reads."""

    cfg: JointServo
    table: ControlTable
    span: tuple[int, int]  # (start address, length)

    def field(self, data: bytes, name: str) -> int | None:
        if not self.table.has(name):
            return None
        reg = self.table[name]
        off = reg.addr - self.span[0]
        return reg.decode(data[off : off + reg.size])


@dataclass
class _Readback:
    """What one cycle read from each servo (raw units)."""

    ticks: dict[int, int] = field(default_factory=dict)
    goal: dict[int, int] = field(default_factory=dict)
    load: dict[int, float] = field(default_factory=dict)
    temperature: dict[int, float] = field(default_factory=dict)
    errors: dict[int, tuple[str, ...]] = field(default_factory=dict)

    def alarms(self) -> dict[int, tuple[str, ...]]:
        out = {}
        for sid, names in self.errors.items():
            hit = tuple(n for n in names if n in ALARMS)
            if hit:
                out[sid] = hit
        return out


class DynamixelArm:
    """The arm's servos on one Dynamixel bus, as an :class:`picker.interfaces.Arm`.

    Usage::

        with DynamixelArm(load_servo_map("hardware/arm4.toml")) as arm:
            arm.enable()                      # safe start: nothing moves
            arm.command_positions(q)          # one cycle: sync write + read back

    Args:
        servo_map: joints, gripper, port, ``on_stop``.
        port: serial device; default the servo map's.
        retries: per transaction (timeouts, corrupt packets, lost broadcast writes).
        latency_ms: USB latency allowance in status timeouts (SDK default 16 ms; a
            pseudo-terminal or an adapter at 1 ms latency can use less).
        clock: time base (wall clock on hardware).
        return_delay_zero: set each servo's return delay time to 0 at open (the factory
            500 us per status packet dominates a cycle). EEPROM: skipped while torque is on.
        limit_velocity: at enable, set each servo's velocity and acceleration profile from
            the joint's ``max_velocity`` and ``max_acceleration`` (see the module docstring).
        max_step_dt: host-side step limit, off when None: each command at most
            ``max_velocity * min(dt, max_step_dt)`` from the previous one.
    """

    def __init__(
        self,
        servo_map: ServoMap,
        *,
        port: str | None = None,
        retries: int = 3,
        latency_ms: float = SDK_LATENCY_MS,
        clock: Clock | None = None,
        return_delay_zero: bool = True,
        limit_velocity: bool = True,
        max_step_dt: float | None = None,
    ) -> None:
        self.servo_map = servo_map
        self.joint_names = servo_map.joint_names
        self.clock: Clock = clock or WallClock()
        self.return_delay_zero = return_delay_zero
        self.limit_velocity = limit_velocity
        self.max_step_dt = None if max_step_dt is None else float(max_step_dt)
        #: Things the safe start chose not to do, for the user to read (e.g. EEPROM locked).
        self.notes: list[str] = []

        servos = servo_map.servos
        protocols = sorted({s.protocol for s in servos})
        if len(protocols) > 1:
            raise ConfigError(
                servo_map.path,
                "one bus speaks one protocol, but the servos use "
                + ", ".join(
                    f"{p} ({', '.join(s.name for s in servos if s.protocol == p)})"
                    for p in protocols
                ),
                key="protocol",
            )
        bauds = sorted({s.baud for s in servos})
        if len(bauds) > 1:
            raise ConfigError(
                servo_map.path, f"one bus runs at one baud rate, got {bauds}", key="baud"
            )
        self.protocol = protocols[0]
        self._servos: dict[int, _Servo] = {}
        for s in servos:
            table = control_table(s.model)
            regs = [table[n] for n in _READBACK_REGISTERS if table.has(n)]
            start = min(r.addr for r in regs)
            self._servos[s.id] = _Servo(s, table, (start, max(r.end for r in regs) - start))
        goal_regs = {
            (v.table["goal_position"].addr, v.table["goal_position"].size)
            for v in self._servos.values()
        }
        if len(goal_regs) > 1:
            raise ConfigError(
                servo_map.path,
                f"one Sync Write needs goal_position at one address, models differ: {goal_regs}",
                key="model",
            )
        self._goal_reg = next(iter(self._servos.values())).table["goal_position"]
        self._names = {s.id: s.name for s in servos}
        self._joints = servo_map.joints
        self._lower = servo_map.lower
        self._upper = servo_map.upper
        self._vmax = np.array([j.max_velocity for j in self._joints])
        self.bus = DynamixelBus(
            port or servo_map.port,
            bauds[0],
            self.protocol,
            retries=retries,
            latency_ms=latency_ms,
            names=self._names,
        )
        self._torque = False  # what the servos were last told
        self._armed = False  # enable() completed: the command state below is valid
        self._fault: PickerError | None = None
        self._q_cmd = np.zeros(len(self._joints))
        self._t_cmd = 0.0
        self._gripper_ticks = servo_map.gripper.closed_ticks
        self._last = _Readback()

    # -- context manager ---------------------------------------------------------------------

    def __enter__(self) -> DynamixelArm:
        self.open()
        return self

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        try:
            self.close()
        except PickerError as e:
            if exc is None:
                raise
            # Do not hide the error that got us here; attach the stop's failure to it.
            exc.add_note(f"while stopping the arm: {e}")

    # -- safe start --------------------------------------------------------------------------

    @property
    def stats(self) -> BusStats:
        return self.bus.stats

    @property
    def torque_enabled(self) -> bool:
        return self._torque

    @property
    def faulted(self) -> PickerError | None:
        """The fault that stopped the arm (until :meth:`enable` succeeds again), or None."""
        return self._fault

    def open(self) -> DynamixelArm:
        """Open the port, ping every servo and check its model; nothing moves.

        Raises:
            PortNotFoundError: the port does not exist (lists the ones that do).
            ServoSetupError: every missing or wrong-model servo, by ID.
        """
        if self.bus.is_open:
            return self
        self.bus.open()
        try:
            missing: dict[int, str] = {}
            wrong: dict[int, tuple[int, int]] = {}
            for sid, s in self._servos.items():
                try:
                    number = self.bus.ping(sid)
                except ServoBusError as e:
                    missing[sid] = e.result
                    continue
                if number != s.table.model_number:
                    wrong[sid] = (number, s.table.model_number)
            if missing or wrong:
                raise ServoSetupError(self.bus.port_name, missing, wrong, self._names)
            self._torque = any(
                self.bus.read(sid, s.table["torque_enable"]) for sid, s in self._servos.items()
            )
            if self.return_delay_zero:
                self._set_return_delay_zero()
        except BaseException:
            self.bus.close()
            raise
        return self

    def _set_return_delay_zero(self) -> None:
        for sid, s in self._servos.items():
            reg = s.table["return_delay_time"]
            if self.bus.read(sid, reg) == 0:
                continue
            if reg.area == "EEPROM" and self.bus.read(sid, s.table["torque_enable"]):
                # Protocol 2.0 locks EEPROM while torque is on; do not drop a held arm for it.
                self.notes.append(
                    f"servo {_who(sid, self._names)}: return delay left as is "
                    "(EEPROM is locked while torque is on)"
                )
                continue
            self.bus.write(sid, reg, 0)

    def enable(self) -> None:
        """Safe start: hold every servo where it is, then enable torque.

        Reads present positions, writes them as goal positions (acknowledged WRITEs, read
        back to be sure), sets the velocity limits, and only then enables torque, so the arm
        does not jump. Clears a previous fault if the servos no longer report alarms.

        Raises:
            ServoAlarm: a servo reports an alarm (torque stays off).
            ServoBusError: the bus failed (torque stays off where it was off).
        """
        self.open()
        rb = self._read_back(raise_alarms=False)
        alarms = rb.alarms()
        if alarms:
            err = ServoAlarm(alarms, self._names)
            self._fault = err
            raise err
        for sid in self._servos:
            self.bus.write(sid, self._goal_reg, rb.ticks[sid])
        check = self._read_back(raise_alarms=False)
        for sid in self._servos:
            if check.goal[sid] != rb.ticks[sid]:
                raise ServoBusError(
                    (sid,),
                    "WRITE goal_position",
                    f"goal reads back {check.goal[sid]}, wrote {rb.ticks[sid]}",
                    0,
                    self._names,
                )
        if self.limit_velocity:
            self._write_motion_profile()
        for sid, s in self._servos.items():
            self.bus.write(sid, s.table["torque_enable"], 1)
        self._torque = True
        self._armed = True
        self._fault = None
        self._q_cmd = np.array([j.ticks_to_rad(rb.ticks[j.id]) for j in self._joints])
        self._gripper_ticks = rb.ticks[self.servo_map.gripper.id]
        self._t_cmd = self.clock.now()
        self._last = check

    def _write_motion_profile(self) -> None:
        """Each servo's velocity and acceleration limits from the servo map (SI -> counts)."""
        for sid, s in self._servos.items():
            for names, value in (
                (_VELOCITY_LIMIT_REGISTERS, s.cfg.max_velocity),
                (_ACCELERATION_LIMIT_REGISTERS, s.cfg.max_acceleration),
            ):
                name = next((n for n in names if s.table.has(n)), None)
                if name is None:
                    self.notes.append(f"servo {_who(sid, self._names)}: none of {names}")
                    continue
                reg = s.table[name]
                # Rounded down, so the servo never exceeds the servo map's limit; at least 1
                # count, since 0 means "no limit" in all of these registers.
                self.bus.write(sid, reg, max(1, math.floor(value / _unit_si(reg) + 1e-9)))

    def disable(self) -> None:
        """Torque off on every servo (the arm goes limp)."""
        self.open()
        errors = self._torque_off_all()
        self._torque = self._armed = False
        if errors:
            raise errors[0]

    def _torque_off_all(self) -> list[PickerError]:
        errors: list[PickerError] = []
        for sid, s in self._servos.items():
            try:
                self.bus.write(sid, s.table["torque_enable"], 0)
            except PickerError as e:
                errors.append(e)
        return errors

    def _hold_all(self) -> list[PickerError]:
        """Goal = present on every servo, torque left on (acknowledged writes)."""
        errors: list[PickerError] = []
        try:
            rb = self._read_back(raise_alarms=False)
        except PickerError as e:
            errors.append(e)
            rb = self._last
        for sid in self._servos:
            if sid not in rb.ticks:
                continue
            try:
                self.bus.write(sid, self._goal_reg, rb.ticks[sid])
            except PickerError as e:
                errors.append(e)
        return errors

    def stop(self) -> list[PickerError]:
        """Stop as the servo map's ``on_stop`` says: hold position, or disable torque.

        Acts only on an arm this object enabled: a read-only session (``picker hw status``)
        never changes what the servos do. Best effort: every servo is tried; the errors met
        are returned, not raised.
        """
        if not self.bus.is_open or not self._armed:
            return []
        self.bus.recover()  # the stop may follow an interrupted transaction
        if self.servo_map.on_stop == "disable":
            errors = self._torque_off_all()
            self._torque = self._armed = False
            return errors
        return self._hold_all()

    def detach(self) -> None:
        """Close the port and leave the servos as they are (``picker hw torque on``)."""
        self._armed = False
        self.bus.close()

    def close(self) -> None:
        """Stop (``on_stop``) and close the port. Raises the first stop error, if any."""
        if not self.bus.is_open:
            return
        try:
            errors = self.stop()
        finally:
            self.bus.close()
        if errors:
            raise errors[0]

    # -- cycles ------------------------------------------------------------------------------

    def _read_back(self, *, raise_alarms: bool = True) -> _Readback:
        """One group read of every servo's read-back span; decodes alarms by name."""
        replies = self.bus.read_spans({sid: s.span for sid, s in self._servos.items()})
        rb = _Readback()
        for sid, s in self._servos.items():
            r = replies[sid]
            rb.ticks[sid] = s.field(r.data, "present_position") or 0
            rb.goal[sid] = s.field(r.data, "goal_position") or 0
            temp = s.field(r.data, "present_temperature")
            rb.temperature[sid] = float("nan") if temp is None else float(temp)
            raw_load = s.field(r.data, "present_load")
            rb.load[sid] = (
                float("nan")
                if raw_load is None
                else s.cfg.direction * _load_fraction(s.table["present_load"], raw_load)
            )
            hw = s.field(r.data, "hardware_error_status")
            if hw is not None:  # Protocol 2.0: the register; the alert bit just flags it
                names = decode_errors(s.table.protocol, hw)
            else:  # Protocol 1.0: the status packet's error byte
                names = decode_errors(s.table.protocol, r.error)
            if not hw and r.error & ALERT_BIT_P2 and s.table.protocol >= 2:
                names = ("alert",)
            rb.errors[sid] = names
        self._last = rb
        alarms = rb.alarms()
        if alarms:
            err = ServoAlarm(alarms, self._names)
            self._fault_stop(err)
            if raise_alarms:
                raise err
        return rb

    def _fault_stop(self, err: PickerError) -> None:
        """Record a fault and stop the arm (best effort; the fault is what gets raised)."""
        first = self._fault is None
        self._fault = err
        if first:
            self.stop()

    def _cycle(self, goals: dict[int, int]) -> _Readback:
        """Sync write of all goals, then read back; resend a write the servos did not get."""
        attempt = 0
        while True:
            self.bus.sync_write(self._goal_reg, goals)
            rb = self._read_back()
            lost = [sid for sid, g in goals.items() if rb.goal[sid] != g]
            if not lost:
                return rb
            self.bus.stats.lost_writes += 1
            if attempt >= self.bus.retries:
                self.bus.stats.failures += 1
                raise ServoBusError(
                    lost,
                    f"SYNC_WRITE {self._goal_reg.name}",
                    "goal position reads back different from the one sent (write lost)",
                    attempt,
                    self._names,
                )
            attempt += 1
            self.bus.stats.retries += 1

    def _run_cycle(self, goals: dict[int, int]) -> _Readback:
        if self._fault is not None:
            raise self._fault
        if not self._armed:
            raise PickerError("arm is not enabled: call enable() first")
        try:
            return self._cycle(goals)
        except ServoAlarm:
            raise  # already stopped in _read_back
        except ServoBusError as e:
            self._fault_stop(e)
            raise

    def _goals(self) -> dict[int, int]:
        goals = {j.id: j.rad_to_ticks(q) for j, q in zip(self._joints, self._q_cmd, strict=True)}
        goals[self.servo_map.gripper.id] = self._gripper_ticks
        return goals

    def limit_command(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """The command actually sent for ``q``: clamped to the limits (and step-limited from
        the last one when ``max_step_dt`` is set).

        Returns:
            joint angles [rad], shape (n_joints,).
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != self._q_cmd.shape:
            raise ValueError(f"expected {self._q_cmd.size} joint angles, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"joint command is not finite: {q}")
        if self.max_step_dt is not None:
            dt = min(max(self.clock.now() - self._t_cmd, 0.0), self.max_step_dt)
            step = self._vmax * dt
            q = np.clip(q, self._q_cmd - step, self._q_cmd + step)
        return np.clip(q, self._lower, self._upper)

    def command_positions(self, q: NDArray[np.float64]) -> None:
        """One control cycle: send joint goals ``q`` [rad] (clamped to the limits), read back.

        All goals, the gripper's included, go out in one Sync Write. The servos run to the
        goal at the servo map's velocity and acceleration (their own profile, set at
        enable), so one call moves the arm all the way; calling every cycle with the next
        set-point is the normal use.

        Raises:
            ServoAlarm: a servo raised an alarm (the arm was stopped).
            ServoBusError: the bus failed after its retries (the arm was stopped).
        """
        q_cmd = self.limit_command(q)
        if self._fault is not None:
            raise self._fault
        self._q_cmd = q_cmd
        self._t_cmd = self.clock.now()
        self._run_cycle(self._goals())

    def set_gripper(self, opening: float) -> None:
        """Set the gripper's opening [m] (clamped to its range) and run one cycle."""
        g = self.servo_map.gripper
        ticks = g.opening_to_ticks(opening)
        lo, hi = sorted(g.rad_to_ticks(v) for v in g.limits_rad)
        self._gripper_ticks = int(min(max(ticks, lo), hi))
        self._run_cycle(self._goals())

    def read_positions(self) -> NDArray[np.float64]:
        """Joint angles [rad] read now, shape (n_joints,).

        Raises:
            ServoAlarm: a servo reports an alarm (the arm is stopped) and none was known.
        """
        self.open()
        rb = self._read_back(raise_alarms=self._fault is None)
        return np.array([j.ticks_to_rad(rb.ticks[j.id]) for j in self._joints])

    @property
    def positions(self) -> NDArray[np.float64]:
        """Joint angles [rad] from the last read-back (no bus traffic)."""
        return np.array(
            [j.ticks_to_rad(self._last.ticks.get(j.id, j.zero_offset_ticks)) for j in self._joints]
        )

    @property
    def commanded(self) -> NDArray[np.float64]:
        """The last joint command sent [rad], after step limit and clamping."""
        return self._q_cmd.copy()

    def present_ticks(self) -> dict[int, int]:
        """Servo ID -> present position [ticks], read now (works with torque off)."""
        return dict(self._read_back(raise_alarms=False).ticks)

    def status(self) -> ArmStatus:
        """Read every servo now: position, temperature, load, decoded errors.

        A servo alarm stops the arm (as ``on_stop`` says) but is reported, not raised.
        """
        self.open()
        rb = self._read_back(raise_alarms=False)
        return self._status_from(rb)

    def _status_from(self, rb: _Readback) -> ArmStatus:
        out = []
        for sid, s in self._servos.items():
            out.append(
                ServoStatus(
                    servo_id=sid,
                    name=s.cfg.name,
                    position=s.cfg.ticks_to_rad(rb.ticks[sid]),
                    temperature_c=rb.temperature[sid],
                    load=rb.load[sid],
                    errors=rb.errors[sid],
                )
            )
        return ArmStatus(servos=out, torque_enabled=self._torque)

    def move_to(
        self,
        q: NDArray[np.float64],
        *,
        tol: float = 0.01,
        timeout: float = 10.0,
        period: float = 0.01,
    ) -> NDArray[np.float64]:
        """Command ``q`` cycle after cycle until every joint is within ``tol`` [rad].

        ``q`` is clamped to the limits first, so a target beyond them ends at the limit.

        Returns:
            the joint angles read on the last cycle.

        Raises:
            PickerError: not reached within ``timeout`` seconds.
        """
        target = np.clip(np.asarray(q, dtype=float), self._lower, self._upper)
        t0 = self.clock.now()
        while True:
            self.command_positions(target)
            pos = self.positions
            if np.all(np.abs(pos - target) <= tol):
                return pos
            if self.clock.now() - t0 > timeout:
                worst = int(np.argmax(np.abs(pos - target)))
                raise PickerError(
                    f"joint {self.joint_names[worst]} at {pos[worst]:.3f} rad did not reach "
                    f"{target[worst]:.3f} rad within {timeout} s"
                )
            self.clock.sleep(period)
