"""The bus's instruction dispatch: one handler per instruction, looked up in a table.

:func:`dispatch` executes one parsed instruction packet on the servos it addresses and
returns the status packets to send, ``(return delay [s], ID, error byte, data)``, in order.
Per-servo instructions (:data:`SERVO_HANDLERS`) run once for each addressed servo, in ID
order; group instructions (:data:`GROUP_HANDLERS`: Sync / Bulk Read and Write) are
broadcast-only and carry their own per-servo parameters.

Which packets get a status, by the e-Manual: none for a broadcast, except PING on Protocol
2.0; otherwise as each servo's Status Return Level allows (0: PING only; 1: PING and READ;
2: all).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from picker.dynamixel import packets as pk
from picker.sim.servo_bus.servo import EmulatedServo

#: One status packet to send: (return delay [s], ID, error byte, data).
Answer = tuple[float, int, int, bytes]


@dataclass
class Instruction:
    """One instruction packet being executed, and the answers it has produced so far."""

    packet: pk.Packet
    protocol: float
    answers: list[Answer] = field(default_factory=list)

    @property
    def p2(self) -> bool:
        return self.protocol >= 2

    @property
    def broadcast(self) -> bool:
        return self.packet.id == pk.BROADCAST_ID

    @property
    def addr_len(self) -> int:
        """Bytes of an address (and a length) in this protocol's parameters."""
        return 2 if self.p2 else 1

    def reply(self, servo: EmulatedServo, kind: str, result: str | None, data: bytes = b"") -> None:
        """Queue ``servo``'s status packet, unless broadcast or its return level says not."""
        silent_broadcast = self.broadcast and not (self.p2 and self.packet.instruction == pk.PING)
        if not silent_broadcast and answers(servo, kind):
            self.answers.append(answer(servo, result, data))


def answers(servo: EmulatedServo, kind: str) -> bool:
    """Whether the status return level lets ``servo`` answer a ``kind`` instruction."""
    level = servo.register_value("status_return_level", 2)
    return kind == "ping" or (kind == "read" and level >= 1) or level >= 2


def answer(servo: EmulatedServo, result: str | None, data: bytes) -> Answer:
    """The status ``servo`` sends for an instruction that ended with ``result``."""
    # ID, error and delay as they are now: a REBOOT or FACTORY_RESET that follows changes them.
    delay = servo.register_value("return_delay_time") * 2e-6
    return delay, servo.id, servo.status_error(result), bytes(data)


# -- per-servo instructions -------------------------------------------------------------------


def _ping(ins: Instruction, s: EmulatedServo) -> None:
    data = bytes(s.memory[0:2]) + bytes([s.register_value("firmware_version")]) if ins.p2 else b""
    ins.reply(s, "ping", None, data)


def _read(ins: Instruction, s: EmulatedServo) -> None:
    if ins.broadcast:
        return  # a READ needs one answering servo
    prm, n = ins.packet.params, ins.addr_len
    if len(prm) != 2 * n:
        ins.reply(s, "read", "data_length" if ins.p2 else "instruction")
        return
    result, data = s.read_bytes(
        int.from_bytes(prm[:n], "little"), int.from_bytes(prm[n:], "little")
    )
    ins.reply(s, "read", result, data)


def _write(ins: Instruction, s: EmulatedServo) -> None:
    """WRITE and REG_WRITE: checked as the firmware does, applied now or at ACTION."""
    prm, n = ins.packet.params, ins.addr_len
    if len(prm) <= n:
        ins.reply(s, "write", "data_length" if ins.p2 else "instruction")
        return
    addr, data = int.from_bytes(prm[:n], "little"), bytes(prm[n:])
    result = s.check_write(addr, data)
    if result is None:
        if ins.packet.instruction == pk.WRITE:
            s.apply_write(addr, data)
        else:
            s.register_write(addr, data)
    ins.reply(s, "write", result)


def _action(ins: Instruction, s: EmulatedServo) -> None:
    ins.reply(s, "write", None if s.action() else "instruction")


def _reboot(ins: Instruction, s: EmulatedServo) -> None:
    ins.reply(s, "write", None)  # sent before the servo restarts: it carries the alarm still
    s.reboot()


def _factory_reset(ins: Instruction, s: EmulatedServo) -> None:
    prm = ins.packet.params
    option = prm[0] if prm else 0xFF
    if ins.p2 and option not in (0x01, 0x02, 0xFF):
        ins.reply(s, "write", "range")
        return
    ins.reply(s, "write", None)  # before the reset: the status carries the ID asked for
    s.factory_reset(option)


def _clear(ins: Instruction, s: EmulatedServo) -> None:
    if not ins.p2:
        _unknown(ins, s)
        return
    result = s.clear_multi_turn() if bytes(ins.packet.params) == b"\x01DXL\x22" else "range"
    ins.reply(s, "write", result)


def _unknown(ins: Instruction, s: EmulatedServo) -> None:
    ins.reply(s, "write", "instruction")


#: Instruction -> handler, run for each addressed servo.
SERVO_HANDLERS: dict[int, Callable[[Instruction, EmulatedServo], None]] = {
    pk.PING: _ping,
    pk.READ: _read,
    pk.WRITE: _write,
    pk.REG_WRITE: _write,
    pk.ACTION: _action,
    pk.REBOOT: _reboot,
    pk.FACTORY_RESET: _factory_reset,
    pk.CLEAR: _clear,
}


# -- group instructions (broadcast ID only) ---------------------------------------------------


def _group_read(ins: Instruction, s: EmulatedServo | None, addr: int, n: int) -> None:
    if s is None or not answers(s, "read"):
        return
    result, data = s.read_bytes(addr, n)
    ins.answers.append(answer(s, result, data))


def _group_write(s: EmulatedServo | None, addr: int, data: bytes) -> None:
    if s is not None and len(data) and s.check_write(addr, data) is None:
        s.apply_write(addr, data)


def _sync_read(ins: Instruction, by_id: Mapping[int, EmulatedServo]) -> None:
    prm = bytes(ins.packet.params)  # P2: addr(2) len(2) id...
    addr, n = _u16(prm, 0), _u16(prm, 2)
    for sid in prm[4:]:
        _group_read(ins, by_id.get(sid), addr, n)


def _bulk_read(ins: Instruction, by_id: Mapping[int, EmulatedServo]) -> None:
    prm = bytes(ins.packet.params)
    if ins.p2:  # (id addr(2) len(2))...
        for i in range(0, len(prm) - 4, 5):
            _group_read(ins, by_id.get(prm[i]), _u16(prm, i + 1), _u16(prm, i + 3))
    else:  # P1: 0x00 (len id addr)...
        for i in range(1, len(prm) - 2, 3):
            _group_read(ins, by_id.get(prm[i + 1]), prm[i + 2], prm[i])


def _sync_write(ins: Instruction, by_id: Mapping[int, EmulatedServo]) -> None:
    prm, w = bytes(ins.packet.params), ins.addr_len  # addr len (id data)...
    addr = int.from_bytes(prm[:w], "little")
    n = int.from_bytes(prm[w : 2 * w], "little")
    if n == 0:
        return
    for i in range(2 * w, len(prm) - n, n + 1):
        _group_write(by_id.get(prm[i]), addr, prm[i + 1 : i + 1 + n])


def _bulk_write(ins: Instruction, by_id: Mapping[int, EmulatedServo]) -> None:
    prm, i = bytes(ins.packet.params), 0  # P2: (id addr(2) len(2) data)...
    while i + 5 <= len(prm):
        sid, addr, n = prm[i], _u16(prm, i + 1), _u16(prm, i + 3)
        if n == 0 or i + 5 + n > len(prm):
            break
        _group_write(by_id.get(sid), addr, prm[i + 5 : i + 5 + n])
        i += 5 + n


#: Group instruction -> handler, and the protocols that have it.
GROUP_HANDLERS: dict[
    int, tuple[Callable[[Instruction, Mapping[int, EmulatedServo]], None], tuple[float, ...]]
] = {
    pk.SYNC_READ: (_sync_read, (2.0,)),
    pk.BULK_READ: (_bulk_read, (1.0, 2.0)),
    pk.SYNC_WRITE: (_sync_write, (1.0, 2.0)),
    pk.BULK_WRITE: (_bulk_write, (2.0,)),
}


def dispatch(
    packet: pk.Packet, protocol: float, servos: list[EmulatedServo], stats: dict[str, int]
) -> list[Answer]:
    """Execute one instruction on the (not silent) servos it addresses; return the answers.

    Counts ``stats["ignored"]`` for a packet no servo here takes (another ID, a silent
    servo, a group instruction not broadcast or not in this protocol, bad parameters).
    """
    by_id = {s.id: s for s in servos if not s.silent}
    ins = Instruction(packet, protocol)
    group = GROUP_HANDLERS.get(packet.instruction)
    if group is not None:
        handler, protocols = group
        if not ins.broadcast or protocol not in protocols:
            stats["ignored"] += 1
            return []
        try:
            handler(ins, by_id)
        except IndexError:  # malformed parameters: a real servo ignores the packet
            stats["ignored"] += 1
        return ins.answers
    targets = (
        list(by_id.values()) if ins.broadcast else [by_id[packet.id]] if packet.id in by_id else []
    )
    if not targets:
        stats["ignored"] += 1
        return []
    run = SERVO_HANDLERS.get(packet.instruction, _unknown)
    for s in sorted(targets, key=lambda s: s.id):
        run(ins, s)
    return ins.answers


def _u16(b: bytes, i: int) -> int:
    if i + 2 > len(b):
        raise IndexError(i)
    return b[i] | b[i + 1] << 8
