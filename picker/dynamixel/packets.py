"""Dynamixel packet codec: Protocol 1.0 checksum, Protocol 2.0 CRC-16 and byte stuffing.

Packet layouts (e-Manual, Protocol 1.0 and 2.0 pages)::

    P1 instruction  FF FF ID LEN INST PARAM... CKSUM          LEN = len(params) + 2
    P1 status       FF FF ID LEN ERR  PARAM... CKSUM          CKSUM = ~(ID + LEN + ... ) & 0xFF
    P2 instruction  FF FF FD 00 ID LEN_L LEN_H INST PARAM... CRC_L CRC_H
    P2 status       FF FF FD 00 ID LEN_L LEN_H 55 ERR PARAM... CRC_L CRC_H
                    LEN = len(stuffed INST..PARAM) + 2; CRC-16 (poly 0x8005) over header..params

:class:`PacketParser` is a pure byte-stream parser (``feed(bytes) -> list[Packet]``): it
skips noise, truncated packets, bad checksums and the other protocol's packets, resyncing on
the next header, the way a servo's receiver does. It keeps no timers; the caller says when
the line has gone idle (:meth:`PacketParser.expire`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

# Instructions (both protocols unless noted).
PING = 0x01
READ = 0x02
WRITE = 0x03
REG_WRITE = 0x04
ACTION = 0x05
FACTORY_RESET = 0x06
REBOOT = 0x08
CLEAR = 0x10  # 2.0
STATUS = 0x55  # 2.0: the instruction byte of a status packet
SYNC_READ = 0x82  # 2.0
SYNC_WRITE = 0x83
BULK_READ = 0x92
BULK_WRITE = 0x93  # 2.0

INSTRUCTION_NAMES: dict[int, str] = {
    PING: "PING",
    READ: "READ",
    WRITE: "WRITE",
    REG_WRITE: "REG_WRITE",
    ACTION: "ACTION",
    FACTORY_RESET: "FACTORY_RESET",
    REBOOT: "REBOOT",
    CLEAR: "CLEAR",
    STATUS: "STATUS",
    SYNC_READ: "SYNC_READ",
    SYNC_WRITE: "SYNC_WRITE",
    BULK_READ: "BULK_READ",
    BULK_WRITE: "BULK_WRITE",
}

BROADCAST_ID = 0xFE

HEADER_P1 = b"\xff\xff"
HEADER_P2 = b"\xff\xff\xfd\x00"

#: Longest packets the official SDK sends or accepts (TXPACKET_MAX_LEN); a length field
#: claiming more is noise, not a packet worth waiting for.
MAX_PACKET_P1 = 250
MAX_PACKET_P2 = 1024


def checksum_p1(body: bytes | Iterable[int]) -> int:
    """Protocol 1.0 checksum of ID, LEN, INST/ERR and params."""
    return ~sum(body) & 0xFF


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16 (IBM/ANSI polynomial 0x8005, init 0, no reflection), as Protocol 2.0 uses."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(data: bytes) -> bytes:
    """Protocol 2.0 byte stuffing: insert 0xFD after every FF FF FD so no header appears."""
    out = bytearray()
    for b in data:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(data: bytes) -> bytes:
    """Undo :func:`stuff`: drop the 0xFD that follows each FF FF FD."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        b = data[i]
        out.append(b)
        stuffed = b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF
        if stuffed and i + 1 < n and data[i + 1] == 0xFD:
            i += 1  # skip the stuffing byte
        i += 1
    return bytes(out)


def instruction_packet(
    protocol: float, servo_id: int, instruction: int, params: bytes = b""
) -> bytes:
    """Bytes of an instruction packet."""
    return _packet(protocol, servo_id, bytes([instruction]) + bytes(params))


def status_packet(protocol: float, servo_id: int, error: int, data: bytes = b"") -> bytes:
    """Bytes of a status packet (P1: ERR in the instruction's place; P2: INST 0x55 then ERR)."""
    if protocol < 2:
        return _packet(protocol, servo_id, bytes([error]) + bytes(data))
    return _packet(protocol, servo_id, bytes([STATUS, error]) + bytes(data))


def _packet(protocol: float, servo_id: int, payload: bytes) -> bytes:
    if protocol < 2:
        body = bytes([servo_id, len(payload) + 1]) + payload
        return HEADER_P1 + body + bytes([checksum_p1(body)])
    payload = stuff(payload)
    n = len(payload) + 2
    head = HEADER_P2 + bytes([servo_id, n & 0xFF, n >> 8])
    crc = crc16(head + payload)
    return head + payload + bytes([crc & 0xFF, crc >> 8])


@dataclass(frozen=True)
class Packet:
    """One packet as parsed off the line.

    Attributes:
        protocol: 1.0 or 2.0.
        id: servo ID (0xFE broadcast).
        instruction: the instruction byte; P2 status packets have 0x55; for P1 status
            packets (same layout as instructions) this is the error byte.
        params: parameters, unstuffed (P2 status: error byte first).
        raw: the packet's bytes as on the line.
        start: stream offset of the packet's first byte (bytes fed before it).
    """

    protocol: float
    id: int
    instruction: int
    params: bytes
    raw: bytes
    start: int

    @property
    def end(self) -> int:
        return self.start + len(self.raw)

    @property
    def name(self) -> str:
        return INSTRUCTION_NAMES.get(self.instruction, f"0x{self.instruction:02X}")


class PacketParser:
    """Incremental parser of one protocol's packets from a noisy byte stream.

    Bytes that cannot start a packet are skipped; a header followed by an impossible length
    or a wrong checksum/CRC costs one byte and the scan resumes right after it, so a real
    packet that follows (or hides inside) garbage is still found.

    Attributes:
        garbage: bytes skipped so far.
        bad_checksum: candidate packets dropped for a wrong checksum / CRC.
    """

    def __init__(self, protocol: float) -> None:
        if protocol not in (1.0, 2.0):
            raise ValueError(f"protocol must be 1.0 or 2.0, got {protocol}")
        self.protocol = protocol
        self._p2 = protocol >= 2
        self._header = HEADER_P2 if self._p2 else HEADER_P1
        self._buf = bytearray()
        self._offset = 0  # stream offset of _buf[0]
        self.garbage = 0
        self.bad_checksum = 0

    @property
    def pending(self) -> int:
        """Bytes held back as the start of a packet not yet complete."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[Packet]:
        """Add bytes from the line; return the complete, valid packets they finish."""
        self._buf += data
        return self._scan()

    def expire(self) -> list[Packet]:
        """The line went idle: abandon incomplete packets (packets found behind them count).

        A servo drops a half-received packet after its inter-byte timeout; the bytes after
        that packet's header are scanned again, in case a real packet started inside it.
        """
        out = self._scan()
        while self._buf:
            self._skip(1)
            out += self._scan()
        return out

    def _skip(self, n: int) -> None:
        del self._buf[:n]
        self._offset += n
        self.garbage += n

    def _scan(self) -> list[Packet]:
        out: list[Packet] = []
        buf = self._buf
        hlen = len(self._header)
        while True:
            i = buf.find(self._header)
            if i < 0:
                # Keep a tail that may be the first bytes of a header.
                keep = 0
                for k in range(min(hlen - 1, len(buf)), 0, -1):
                    if buf.endswith(self._header[:k]):
                        keep = k
                        break
                self._skip(len(buf) - keep)
                return out
            if i:
                self._skip(i)
            if self._p2:
                if len(buf) < 7:
                    return out
                length = buf[5] | buf[6] << 8
                total = length + 7
                if length < 3 or total > MAX_PACKET_P2 or buf[4] == 0xFF:
                    self._skip(1)
                    continue
            else:
                if len(buf) < 4:
                    return out
                length = buf[3]
                total = length + 4
                # ID 0xFF is never valid: it is an extra header byte (FF FF FF ...).
                if buf[2] == 0xFF or length < 2 or total > MAX_PACKET_P1:
                    self._skip(1)
                    continue
            if len(buf) < total:
                return out
            raw = bytes(buf[:total])
            if self._p2:
                ok = crc16(raw[:-2]) == (raw[-2] | raw[-1] << 8)
            else:
                ok = checksum_p1(raw[2:-1]) == raw[-1]
            if not ok:
                self.bad_checksum += 1
                self._skip(1)
                continue
            if self._p2:
                payload = unstuff(raw[7:-2])
                pkt = Packet(2.0, raw[4], payload[0], payload[1:], raw, self._offset)
            else:
                pkt = Packet(1.0, raw[2], raw[4], raw[5:-1], raw, self._offset)
            del buf[:total]
            self._offset += total
            out.append(pkt)


def parse_all(protocol: float, data: bytes) -> list[Packet]:
    """Every valid packet in ``data`` (a finished stream: trailing partials are dropped)."""
    p = PacketParser(protocol)
    return p.feed(data) + p.expire()


def status_fields(pkt: Packet) -> tuple[int, int, bytes]:
    """``(id, error, data)`` of a status packet in either protocol."""
    if pkt.protocol < 2:
        return pkt.id, pkt.instruction, pkt.params
    if pkt.instruction != STATUS or not pkt.params:
        raise ValueError(f"not a status packet: {pkt.raw.hex(' ')}")
    return pkt.id, pkt.params[0], pkt.params[1:]
