"""The official Dynamixel SDK, used directly as an independent peer, against the emulator.

Everything goes over a real pseudo-terminal: ``dynamixel_sdk.PortHandler`` opens the pty's
slave device with pyserial exactly as it opens ``/dev/ttyUSB0``. Where time matters (speeds,
a scheduled alarm) the emulator runs on a stepped clock the test advances; where the line's
own timing matters (the return delay, fault counts) it is the in-process ``emu://`` port,
whose answers arrive on that clock as a wire at 1 Mbps would deliver them.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import dynamixel_sdk as sdk
import pytest

from picker.clock import SimClock
from picker.dynamixel import packets as pk
from picker.dynamixel.control_table import control_table
from picker.dynamixel.servo_map import load_servo_map
from picker.hardware.ports import LatencyPortHandler
from picker.paths import data_path
from picker.sim.servo_bus import NO_LOAD_RPM, ServoBusEmulator

ARMS = {1.0: "arm4.toml", 2.0: "arm5.toml"}


pytestmark = pytest.mark.usefixtures("sdk_latency_allowance")


class Peer:
    """One SDK session on an emulated bus."""

    def __init__(self, bus: ServoBusEmulator, protocol: float, model: str) -> None:
        self.bus = bus
        self.protocol = protocol
        self.t = control_table(model)
        # The SDK's own port handler on a pty; on the in-process port the SDK's handler
        # subclass that opens by URL (with a 1 ms latency allowance: nothing there is late).
        local = bus.transport == "local"
        self.port = LatencyPortHandler(bus.port, 1.0) if local else sdk.PortHandler(bus.port)
        assert self.port.openPort(), f"SDK could not open {bus.port}"
        # A pty accepts the termios baud rates; the SDK uses only those (no custom-baud ioctl).
        assert self.port.setBaudRate(1_000_000)
        self.ph = sdk.PacketHandler(protocol)

    def addr(self, name: str) -> int:
        return self.t[name].addr

    def size(self, name: str) -> int:
        return self.t[name].size

    def read(self, sid: int, name: str) -> tuple[int, int, int]:
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}
        return fn[self.size(name)](self.port, sid, self.addr(name))

    def write(self, sid: int, name: str, value: int) -> tuple[int, int]:
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}
        return fn[self.size(name)](self.port, sid, self.addr(name), value)

    def close(self) -> None:
        self.port.closePort()


def make_peer(protocol: float, **bus_kwargs: object) -> tuple[ServoBusEmulator, Peer]:
    smap = load_servo_map(data_path("hardware", ARMS[protocol]))
    bus = ServoBusEmulator(smap, **bus_kwargs).start()  # type: ignore[arg-type]
    return bus, Peer(bus, protocol, smap.joints[0].model)


@pytest.fixture(params=[1.0, 2.0], ids=["p1", "p2"])
def peer(request: pytest.FixtureRequest) -> Iterator[Peer]:
    bus, p = make_peer(request.param)
    try:
        yield p
    finally:
        p.close()
        bus.stop()


def bulk_read(peer: Peer, br: sdk.GroupBulkRead) -> int:
    """``GroupBulkRead.txRxPacket``, except that on Protocol 1.0 dynamixel-sdk 4.1.0's
    GroupBulkRead.txPacket passes a ``fast_option`` argument Protocol1PacketHandler.bulkReadTx
    does not take (TypeError); so send the group's own parameters with the handler's
    bulkReadTx and receive with the group's rxPacket, which is what txRxPacket does."""
    if peer.protocol == 2.0:
        return br.txRxPacket()
    br.makeParam()
    result = peer.ph.bulkReadTx(peer.port, br.param, len(br.data_dict) * 3)
    return result if result != sdk.COMM_SUCCESS else br.rxPacket()


def ok(result: int, error: int, peer: Peer) -> None:
    assert result == sdk.COMM_SUCCESS, peer.ph.getTxRxResult(result)
    assert error == 0, peer.ph.getRxPacketError(error)


def test_ping_every_servo_model_number(peer: Peer) -> None:
    ids = sorted(peer.bus.servos)
    assert ids == ([1, 2, 3, 4, 5] if peer.protocol == 1.0 else [1, 2, 3, 4, 5, 6])
    for sid in ids:
        model, result, error = peer.ph.ping(peer.port, sid)
        ok(result, error, peer)
        assert model == peer.t.model_number
    _, result, _ = peer.ph.ping(peer.port, 42)  # nobody there
    assert result == sdk.COMM_RX_TIMEOUT


def test_broadcast_ping_p2() -> None:
    bus, p = make_peer(2.0)
    try:
        found, result = p.ph.broadcastPing(p.port)
        assert result == sdk.COMM_SUCCESS, p.ph.getTxRxResult(result)
        assert found == {sid: [30, 41] for sid in range(1, 7)}  # model 30, firmware 41
    finally:
        p.close()
        bus.stop()


def test_read_initial_state_is_the_arm_at_zero(peer: Peer) -> None:
    for s in load_servo_map(data_path("hardware", ARMS[peer.protocol])).servos:
        pos, result, error = peer.read(s.id, "present_position")
        ok(result, error, peer)
        assert pos == s.zero_offset_ticks
        goal, result, error = peer.read(s.id, "goal_position")
        ok(result, error, peer)
        assert goal == pos  # after power-up the goal is where the horn is
        torque, result, error = peer.read(s.id, "torque_enable")
        ok(result, error, peer)
        assert torque == 0


@pytest.mark.parametrize("protocol", [1.0, 2.0], ids=["p1", "p2"])
def test_write_goal_and_torque_moves_at_the_speed_limit(protocol: float) -> None:
    clock = SimClock()
    bus, peer = make_peer(protocol, clock=clock)
    try:
        speed = "moving_speed" if protocol == 1.0 else "profile_velocity"
        unit = 0.114 if protocol == 1.0 else 0.229  # rpm per count
        ok(*peer.write(3, speed, 100), peer)
        ok(*peer.write(3, "goal_position", 2048 + 400), peer)
        ok(*peer.write(3, "torque_enable", 1), peer)
        moving, result, error = peer.read(3, "moving")
        ok(result, error, peer)
        assert moving == 1
        clock.sleep(0.15)  # 30 motion steps of 5 ms on the emulator's clock
        pos, result, error = peer.read(3, "present_position")
        ok(result, error, peer)
        rate = 100 * unit * 4096 / 60  # ticks/s
        assert pos - 2048 == round(rate * 0.15)  # exactly the commanded speed
        vel_name = "present_speed" if protocol == 1.0 else "present_velocity"
        vel, result, error = peer.read(3, vel_name)
        ok(result, error, peer)
        vel_unit = 0.11 if protocol == 1.0 else 0.229
        assert vel * vel_unit == pytest.approx(100 * unit, rel=0.06)
        clock.sleep(400 / rate)  # long enough for the rest of the way
        assert peer.read(3, "present_position")[0] == 2448
        assert peer.read(3, "moving")[0] == 0
    finally:
        peer.close()
        bus.stop()


def test_sync_write_then_sync_or_bulk_read_back(peer: Peer) -> None:
    ids = sorted(peer.bus.servos)
    goal_addr, goal_len = peer.addr("goal_position"), peer.size("goal_position")
    sw = sdk.GroupSyncWrite(peer.port, peer.ph, goal_addr, goal_len)
    goals = {sid: 1000 + 100 * sid for sid in ids}
    for sid, g in goals.items():
        assert sw.addParam(sid, list(g.to_bytes(goal_len, "little")))
    assert sw.txPacket() == sdk.COMM_SUCCESS
    # No status answers a sync write: wait for the emulator to have taken it off the line.
    deadline = time.monotonic() + 1.0
    while peer.bus.stats["packets_in"] < 1 and time.monotonic() < deadline:
        time.sleep(0.002)
    assert {sid: s.read("goal_position") for sid, s in peer.bus.servos.items()} == goals

    # Bulk read (both protocols): each servo a different register.
    br = sdk.GroupBulkRead(peer.port, peer.ph)
    for sid in ids:
        name = "goal_position" if sid % 2 else "present_temperature"
        assert br.addParam(sid, peer.addr(name), peer.size(name))
    result = bulk_read(peer, br)
    assert result == sdk.COMM_SUCCESS, peer.ph.getTxRxResult(result)
    for sid in ids:
        name = "goal_position" if sid % 2 else "present_temperature"
        assert br.isAvailable(sid, peer.addr(name), peer.size(name))
        expected = goals[sid] if sid % 2 else 30
        assert br.getData(sid, peer.addr(name), peer.size(name)) == expected

    if peer.protocol == 2.0:  # Sync Read exists on Protocol 2.0 only
        sr = sdk.GroupSyncRead(peer.port, peer.ph, goal_addr, goal_len)
        for sid in ids:
            assert sr.addParam(sid)
        result = sr.txRxPacket()
        assert result == sdk.COMM_SUCCESS, peer.ph.getTxRxResult(result)
        assert {sid: sr.getData(sid, goal_addr, goal_len) for sid in ids} == goals


def test_write_read_only_register_is_an_access_error(peer: Peer) -> None:
    result, error = peer.write(2, "present_position", 100)
    assert result == sdk.COMM_SUCCESS
    if peer.protocol == 1.0:
        assert error == 0x08  # P1 has no access error; the MX answers Range Error
    else:
        assert error == 0x07, peer.ph.getRxPacketError(error)  # Access Error
    assert peer.read(2, "present_position")[0] == 2048


def test_eeprom_locked_while_torque_on(peer: Peer) -> None:
    ok(*peer.write(2, "torque_enable", 1), peer)
    result, error = peer.write(2, "return_delay_time", 0)
    assert result == sdk.COMM_SUCCESS
    if peer.protocol == 2.0:
        assert error == 0x07  # Access Error: EEPROM is locked while torque is on
        assert peer.bus.servos[2].read("return_delay_time") == 250
        ok(*peer.write(2, "torque_enable", 0), peer)
        ok(*peer.write(2, "return_delay_time", 0), peer)
    else:
        assert error == 0  # Protocol 1.0 firmware writes EEPROM with torque on
    assert peer.bus.servos[2].read("return_delay_time") == 0


def test_goal_outside_limits_rejected(peer: Peer) -> None:
    limit = "ccw_angle_limit" if peer.protocol == 1.0 else "max_position_limit"
    peer.bus.servos[4].write(limit, 3000)
    result, error = peer.write(4, "goal_position", 3500)
    assert result == sdk.COMM_SUCCESS
    assert error == (0x02 if peer.protocol == 1.0 else 0x06)  # Angle Limit / Data Limit
    assert peer.read(4, "goal_position")[0] == 2048


def test_status_return_level(peer: Peer) -> None:
    # The write that sets level 1 is already answered by its rule: no status for writes.
    assert peer.write(1, "status_return_level", 1)[0] == sdk.COMM_RX_TIMEOUT
    assert peer.bus.servos[1].read("status_return_level") == 1
    # Level 1: reads answer, writes do not (but still apply).
    assert peer.write(1, "led", 1)[0] == sdk.COMM_RX_TIMEOUT
    led, result, error = peer.read(1, "led")
    ok(result, error, peer)
    assert led == 1
    assert peer.write(1, "status_return_level", 0)[0] == sdk.COMM_RX_TIMEOUT
    # Level 0: only PING answers.
    assert peer.read(1, "led")[1] == sdk.COMM_RX_TIMEOUT
    assert peer.bus.servos[1].read("status_return_level") == 0
    if peer.protocol == 2.0:
        model, result, error = peer.ph.ping(peer.port, 1)
        ok(result, error, peer)
        assert model == 30
    else:  # the P1 SDK's ping() also READs the model number, which level 0 leaves unanswered
        rx, result, error = peer.ph.txRxPacket(peer.port, [0xFF, 0xFF, 1, 2, sdk.INST_PING, 0])
        ok(result, error, peer)
        assert rx[:5] == [0xFF, 0xFF, 1, 2, 0]


@pytest.mark.parametrize("protocol", [1.0, 2.0], ids=["p1", "p2"])
def test_return_delay_time_is_honoured(protocol: float) -> None:
    """Each status packet waits the servo's return delay (2 us a count) before it goes out:
    on the in-process port a READ then takes exactly that much longer on the clock."""
    clock = SimClock()
    bus, peer = make_peer(protocol, clock=clock, transport="local")
    try:

        def latency() -> float:
            t = clock.now()
            pos, result, _ = peer.read(5, "present_position")
            assert result == sdk.COMM_SUCCESS and pos == 2048
            return clock.now() - t

        ok(*peer.write(5, "return_delay_time", 254), peer)  # 508 us
        slow = latency()
        ok(*peer.write(5, "return_delay_time", 0), peer)
        fast = latency()
        assert slow - fast == pytest.approx(508e-6, abs=1e-9)
        # what is left is the wire: both packets' bytes at 10 bits a byte, 1 Mbps
        n = 8 + 8 if protocol == 1.0 else 14 + 15
        assert fast == pytest.approx(n * 10e-6, abs=1e-9)
        # and the emulator itself says so, without any link
        raw = pk.instruction_packet(protocol, 5, pk.READ, _read_params(protocol, peer))
        ok(*peer.write(5, "return_delay_time", 100), peer)
        ((delay, _),) = bus.process(raw)
        assert delay == pytest.approx(200e-6)
    finally:
        peer.close()
        bus.stop()


def _read_params(protocol: float, peer: Peer) -> bytes:
    addr, size = peer.addr("present_position"), peer.size("present_position")
    if protocol == 1.0:
        return bytes([addr, size])
    return addr.to_bytes(2, "little") + size.to_bytes(2, "little")


def test_silent_servo_times_out_others_answer(peer: Peer) -> None:
    peer.bus.servos[3].silent = True
    _, result, _ = peer.ph.ping(peer.port, 3)
    assert result == sdk.COMM_RX_TIMEOUT
    _, result, error = peer.ph.ping(peer.port, 4)
    ok(result, error, peer)
    br = sdk.GroupBulkRead(peer.port, peer.ph)
    for sid in (2, 3):
        assert br.addParam(sid, peer.addr("present_position"), peer.size("present_position"))
    assert bulk_read(peer, br) == sdk.COMM_RX_TIMEOUT
    assert not br.isAvailable(3, peer.addr("present_position"), peer.size("present_position"))
    assert peer.bus.stats["ignored"] >= 1


def test_injected_overload_alarm_shows_and_cuts_torque(peer: Peer) -> None:
    ok(*peer.write(2, "torque_enable", 1), peer)
    peer.bus.servos[2].inject_alarm("overload")
    torque, result, error = peer.read(2, "torque_enable")
    assert result == sdk.COMM_SUCCESS
    assert torque == 0  # default Shutdown selects overload
    if peer.protocol == 1.0:
        assert error == 0x20, peer.ph.getRxPacketError(error)  # bit 5: overload
        peer.bus.servos[2].clear_alarm("overload")
        ok(*peer.write(2, "torque_enable", 1), peer)
        assert peer.read(2, "torque_enable")[0] == 1
    else:
        assert error == 0x80  # alert bit: read Hardware Error Status
        hw, result, error = peer.read(2, "hardware_error_status")
        assert (hw, error) == (0x20, 0x80)
        # Latched: torque cannot come back until REBOOT.
        assert peer.write(2, "torque_enable", 1) == (sdk.COMM_SUCCESS, 0x80)
        assert peer.read(2, "torque_enable")[0] == 0
        # The REBOOT status still carries the alert: it is sent before the servo restarts.
        assert peer.ph.reboot(peer.port, 2) == (sdk.COMM_SUCCESS, 0x80)
        hw, result, error = peer.read(2, "hardware_error_status")
        ok(result, error, peer)
        assert hw == 0


def test_input_voltage_alarm_does_not_shut_down(peer: Peer) -> None:
    ok(*peer.write(1, "torque_enable", 1), peer)
    peer.bus.servos[1].inject_alarm("input_voltage")
    torque, result, error = peer.read(1, "torque_enable")
    assert result == sdk.COMM_SUCCESS and torque == 1
    assert error == (0x01 if peer.protocol == 1.0 else 0x80)


def test_scheduled_alarm_fires_after_delay() -> None:
    clock = SimClock()
    bus, p = make_peer(2.0, clock=clock)
    try:
        bus.schedule_alarm(4, "overheating", after_s=0.2)
        assert p.read(4, "hardware_error_status")[:2] == (0, sdk.COMM_SUCCESS)
        clock.sleep(0.19)
        assert p.read(4, "hardware_error_status") == (0, sdk.COMM_SUCCESS, 0)
        clock.sleep(0.02)
        assert p.read(4, "hardware_error_status") == (0x04, sdk.COMM_SUCCESS, 0x80)
    finally:
        p.close()
        bus.stop()


@pytest.mark.parametrize("protocol", [1.0, 2.0], ids=["p1", "p2"])
def test_dropped_and_corrupted_status_packets_are_counted(protocol: float) -> None:
    # In-process: a lost answer is one injected, never one that came late.
    bus, p = make_peer(protocol, drop=0.1, corrupt=0.1, seed=7, transport="local")
    try:
        failures = 0
        for _ in range(150):
            pos, result, error = p.read(1, "present_position")
            if result != sdk.COMM_SUCCESS:
                failures += 1
            else:
                assert (pos, error) == (2048, 0)  # what gets through is right
        faults = bus.stats["dropped"] + bus.stats["corrupted"]
        assert 15 <= faults <= 50  # ~20 % of 150
        assert failures == faults  # every fault is seen as a failure, none slips through
        assert bus.stats["answered"] == 150 - bus.stats["dropped"]
    finally:
        p.close()
        bus.stop()


def test_moving_speed_zero_is_no_load_speed() -> None:
    clock = SimClock()
    bus, p = make_peer(1.0, clock=clock)
    try:
        ok(*p.write(1, "moving_speed", 0), p)
        ok(*p.write(1, "goal_position", 4000), p)
        ok(*p.write(1, "torque_enable", 1), p)
        clock.sleep(0.1)
        speed, result, error = p.read(1, "present_speed")
        ok(result, error, p)
        assert speed * 0.11 == pytest.approx(NO_LOAD_RPM, rel=0.01)
    finally:
        p.close()
        bus.stop()
