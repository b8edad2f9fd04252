"""Packet codec and the pure stream parser (no pty here; see test_servo_bus*.py for that)."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from picker.dynamixel import packets as pk


def _all_packets(emanual: dict):
    for proto, key in ((2.0, "protocol2"), (1.0, "protocol1")):
        for name, e in emanual[key].items():
            for hexs in ([e["inst"]] if e["inst"] else []) + e["status"]:
                yield proto, name, bytes.fromhex(hexs)


def test_emanual_packets_parse_and_rebuild_byte_for_byte(emanual: dict) -> None:
    n = 0
    for proto, name, raw in _all_packets(emanual):
        (p,) = pk.parse_all(proto, raw)
        assert p.raw == raw, name
        if proto == 2.0 and p.instruction == pk.STATUS:
            sid, err, data = pk.status_fields(p)
            rebuilt = pk.status_packet(proto, sid, err, data)
        else:
            rebuilt = pk.instruction_packet(proto, p.id, p.instruction, p.params)
        assert rebuilt == raw, f"{name}: {rebuilt.hex(' ')} != {raw.hex(' ')}"
        n += 1
    assert n == 43  # 13 + 8 instructions, 22 status packets in the e-Manual


def test_crc_and_checksum_known_values() -> None:
    # e-Manual Protocol 2.0 ping to ID 1 ends with CRC 19 4E; Protocol 1.0 example checksum DC.
    assert pk.crc16(bytes.fromhex("FF FF FD 00 01 03 00 01")) == 0x4E19
    assert pk.checksum_p1(bytes.fromhex("01 05 03 0C 64 AA")) == 0xDC


def test_byte_stuffing_round_trip_and_on_the_wire() -> None:
    data = bytes.fromhex("FF FF FD 01 FF FF FD")
    assert pk.stuff(data) == bytes.fromhex("FF FF FD FD 01 FF FF FD FD")
    assert pk.unstuff(pk.stuff(data)) == data
    # A write whose data is FF FF FD: the packet carries the stuffed bytes, the parser unstuffs.
    raw = pk.instruction_packet(2.0, 1, pk.WRITE, bytes.fromhex("74 00 FF FF FD 00"))
    assert bytes.fromhex("FF FF FD FD") in raw[7:] and raw[5] == 3 + 7
    (p,) = pk.parse_all(2.0, raw)
    assert p.params == bytes.fromhex("74 00 FF FF FD 00")


def test_other_protocol_and_partials_are_skipped() -> None:
    p1 = pk.instruction_packet(1.0, 1, pk.PING)
    p2 = pk.instruction_packet(2.0, 1, pk.PING)
    assert [p.raw for p in pk.parse_all(1.0, p2 + p1 + p2[:5])] == [p1]
    assert [p.raw for p in pk.parse_all(2.0, p1 + p2 + p1 + p2[:-1])] == [p2]
    # Three header bytes (FF FF FF) are tolerated on Protocol 1.0.
    assert [p.raw for p in pk.parse_all(1.0, b"\xff" + p1)] == [p1]


def test_bad_checksum_counted_and_resynced() -> None:
    good = pk.instruction_packet(2.0, 3, pk.READ, bytes.fromhex("84 00 04 00"))
    bad = bytearray(good)
    bad[-1] ^= 0x01
    parser = pk.PacketParser(2.0)
    out = parser.feed(bytes(bad) + good)
    assert [p.raw for p in out] == [good]
    assert parser.bad_checksum == 1
    assert out[0].start == len(bad)


def test_byte_at_a_time_equals_all_at_once() -> None:
    stream = b"\x00\xff" + pk.instruction_packet(2.0, 1, pk.PING) + b"\xfd\xff\xff"
    stream += pk.instruction_packet(2.0, 2, pk.READ, b"\x84\x00\x04\x00")
    parser = pk.PacketParser(2.0)
    got = [p for b in stream for p in parser.feed(bytes([b]))]
    assert [p.raw for p in got] == [p.raw for p in pk.parse_all(2.0, stream)]
    assert [p.id for p in got] == [1, 2]


# Noise biased towards header bytes, so it forms partial and fake headers often.
_noise = st.lists(
    st.one_of(st.sampled_from([0xFF, 0xFD, 0x00, 0x01, 0xFE]), st.integers(0, 255)), max_size=300
).map(bytes)


@settings(max_examples=300, deadline=200, suppress_health_check=[HealthCheck.too_slow])
@given(
    garbage=_noise,
    protocol=st.sampled_from([1.0, 2.0]),
    cut=st.integers(0, 20),
    sid=st.integers(0, 252),
)
def test_parser_survives_garbage_and_finds_the_packet_after_it(
    garbage: bytes, protocol: float, cut: int, sid: int
) -> None:
    valid = pk.instruction_packet(protocol, sid, pk.READ, bytes([0x84, 0x00, 0x04, 0x00]))
    # A truncated packet in the stream as well, as a sender cut off mid-packet leaves it.
    truncated = valid[: min(cut, len(valid) - 1)]
    stream = garbage + truncated + valid
    parser = pk.PacketParser(protocol)
    got = parser.feed(stream) + parser.expire()
    assert parser.pending == 0
    for p in got:  # everything returned is a real, checksum-valid packet of this protocol
        assert pk.parse_all(protocol, p.raw)[0].raw == p.raw
        assert stream[p.start : p.end] == p.raw
    start = len(garbage) + len(truncated)
    found = any(p.start == start and p.raw == valid for p in got)
    # The only way to miss it: noise that happens to form a checksum-valid packet overlapping it.
    overlapped = any(p.start < start < p.end for p in got)
    assert found or overlapped


@settings(max_examples=200, deadline=200)
@given(
    data=st.binary(max_size=2000), protocol=st.sampled_from([1.0, 2.0]), chunk=st.integers(1, 64)
)
def test_parser_never_crashes_or_holds_more_than_one_packet(
    data: bytes, protocol: float, chunk: int
) -> None:
    parser = pk.PacketParser(protocol)
    got = []
    for i in range(0, len(data), chunk):
        got += parser.feed(data[i : i + chunk])
        # Bounded memory: never more than one maximal packet waits for its remaining bytes.
        assert parser.pending <= (pk.MAX_PACKET_P2 if protocol == 2.0 else pk.MAX_PACKET_P1)
    got += parser.expire()
    assert parser.pending == 0
    # Every byte is accounted for: in a returned packet or counted as skipped.
    assert parser.garbage + sum(len(p.raw) for p in got) == len(data)
