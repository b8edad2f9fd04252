"""Late status packets: the driver's timeouts against a loaded host (issue 15, item 7).

Two HIL runs on a loaded 2-core machine: the emulator's thread (or a real adapter's latency
timer) answers later than the SDK's 34 ms status timeout. The driver must take a late answer
as late, not as lost and then as the answer to the next instruction, and still say clearly
when a servo does not answer at all. Real pseudo-terminal, wall clock: lateness is real
time here.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest

from picker.dynamixel.servo_map import load_servo_map
from picker.hardware import DynamixelArm, ServoBusError
from picker.paths import data_path
from picker.sim.servo_bus import ServoBusEmulator

ARM4 = load_servo_map(data_path("hardware", "arm4.toml"))  # MX-28, Protocol 1.0
ARM5 = load_servo_map(data_path("hardware", "arm5.toml"))  # MX-28(2.0), Protocol 2.0
MAPS = pytest.mark.parametrize("servo_map", [ARM4, ARM5], ids=["arm4-P1", "arm5-P2"])

# Lateness is real time on the pty (the SDK's own 34 ms window, to be overrun on purpose).
pytestmark = pytest.mark.realtime
TIMEOUT_TEXT = "[TxRxResult] There is no status packet!"


@MAPS
@pytest.mark.parametrize("late_s", [0.03, 0.05])
def test_one_late_status_packet_is_neither_a_fault_nor_a_stale_answer(
    servo_map, late_s: float
) -> None:
    """A status packet 30-50 ms late (the SDK allows 34 ms): the read succeeds, and the
    next instructions get their own answers, not the late one."""
    start = {s.id: 1000 + 300 * s.id for s in servo_map.servos}
    with ServoBusEmulator(servo_map, initial_ticks=start) as emu:
        for s in emu.servos.values():
            s.write("present_temperature", 30 + s.id)
        with DynamixelArm(servo_map, port=emu.port) as arm:  # the SDK's 16 ms latency
            sid = servo_map.joints[1].id
            temp = arm.bus.read(sid, emu.servos[sid].table["present_temperature"])
            assert temp == 30 + sid
            emu.delay_status(late_s, count=1, servo_id=sid)
            reg = emu.servos[sid].table["present_position"]
            assert arm.bus.read(sid, reg) == start[sid]
            # The next reads are of other registers: a stale answer would give wrong values.
            for _ in range(3):
                t = arm.bus.read(sid, emu.servos[sid].table["present_temperature"])
                assert t == 30 + sid
                assert arm.bus.read(sid, reg) == start[sid]
            assert arm.present_ticks() == start
            assert arm.stats.failures == 0


@MAPS
def test_a_run_of_late_packets_is_survived(servo_map) -> None:
    """Every status packet 40 ms late for a while (a host busy for a fraction of a second):
    the control cycles go on; each retry waits longer than the one before."""
    with ServoBusEmulator(servo_map) as emu, DynamixelArm(servo_map, port=emu.port) as arm:
        arm.enable()
        q = arm.read_positions()
        emu.delay_status(0.04, count=12)
        for _ in range(30):
            if emu.stats["delayed"] == 12:
                break
            arm.command_positions(q)
        assert emu.stats["delayed"] == 12
        assert arm.faulted is None
        assert arm.stats.failures == 0
        assert arm.stats.timeouts >= 1  # it was late, and the driver noticed
        np.testing.assert_array_equal(arm.read_positions(), q)


@MAPS
def test_a_missing_servo_is_still_named_within_a_bounded_time(
    servo_map, caplog: pytest.LogCaptureFixture
) -> None:
    """The longer waits do not hide a dead servo: it is named after the retries, each
    retry logged, in bounded time."""
    with ServoBusEmulator(servo_map) as emu, DynamixelArm(servo_map, port=emu.port) as arm:
        sid = servo_map.joints[2].id
        emu.servos[sid].silent = True
        caplog.set_level(logging.WARNING, logger="picker.hardware")
        caplog.clear()
        t0 = time.monotonic()
        with pytest.raises(ServoBusError) as ei:
            arm.bus.read(sid, emu.servos[sid].table["present_position"])
        elapsed = time.monotonic() - t0
    assert ei.value.servo_ids == (sid,)
    assert ei.value.retries == 3
    assert TIMEOUT_TEXT in str(ei.value) and servo_map.joints[2].name in str(ei.value)
    assert elapsed < 2.0  # 0.6 s of status timeouts, with room for a loaded machine
    name = servo_map.joints[2].name
    retries = [r.getMessage() for r in caplog.records if "retry" in r.getMessage()]
    assert [m for m in retries if name in m and "READ present_position" in m] == [
        f"servo {sid} ({name}): READ present_position: {TIMEOUT_TEXT} after {w} ms; retry {k} of 3"
        for k, w in ((1, 34), (2, 66), (3, 130))
    ]


def test_waiting_for_a_status_packet_leaves_the_cpu_free() -> None:
    """The SDK polls the port until a status packet is complete; with a zero read timeout
    that loop spun, holding a core and the interpreter lock, and so starved the emulated
    bus's thread (and the other HIL run) on a loaded machine: the answers it waited for
    came later still. The wait now sleeps in ``select`` between bytes."""
    with ServoBusEmulator(ARM4) as emu, DynamixelArm(ARM4, port=emu.port, latency_ms=100.0) as arm:
        reg = emu.servos[1].table["present_position"]
        emu.delay_status(0.1, count=1)
        wall, cpu = time.monotonic(), time.thread_time()
        arm.bus.read(1, reg)
        wall, cpu = time.monotonic() - wall, time.thread_time() - cpu
    assert wall >= 0.1 and arm.stats.timeouts == 0
    # a spinning wait costs about the whole wall time; a sleeping one measured 10 ms of 102
    # (the SDK's per-byte bookkeeping), once just over a 10 % bound: a third separates them
    assert cpu < 0.3 * wall, f"{cpu * 1e3:.1f} ms of CPU in a {wall * 1e3:.0f} ms wait"


def test_an_emulator_slower_than_real_time_still_answers_in_time() -> None:
    """On a loaded machine a motion step can take longer than the 5 ms it models (two HIL
    runs on 2 busy cores: ~4 ms of CPU a step, with the simulated arm following). The
    emulator then fell ever further behind, catching up 400 steps before each answer, and
    every status packet came too late: the run FAULTed and no stop got through. Now it
    crosses the gap in one step and answers."""
    with ServoBusEmulator(ARM4) as emu:
        emu.on_step = lambda _ticks: time.sleep(0.008)  # each 5 ms step takes 8 ms
        # An 82 ms status timeout: catching up 400 steps took 3 s; 2 take 16 ms.
        with DynamixelArm(ARM4, port=emu.port, latency_ms=40.0) as arm:
            for _ in range(10):
                arm.read_positions()
            assert arm.stats.failures == 0


@MAPS
def test_a_stale_packet_without_data_taken_by_ping_is_retried(servo_map, monkeypatch) -> None:
    """Under load a ping's late status (no data) could be read as the answer to the SDK's
    model-number read that follows it (Protocol 1.0): the SDK then raised IndexError out of
    the driver (a traceback at open). It is a corrupt answer, retried."""
    from picker.clock import SimClock

    clock = SimClock()
    with ServoBusEmulator(servo_map, clock=clock, transport="local") as emu:
        arm = DynamixelArm(servo_map, port=emu.port, clock=clock)
        ph = arm.bus.ph
        stale = {"left": 1}
        read_tx_rx, tx_rx_packet = ph.readTxRx, ph.txRxPacket

        def short_read(port, dxl_id, address, length):  # P1: the model number's READ
            if stale["left"]:
                stale["left"] -= 1
                read_tx_rx(port, dxl_id, address, length)
                return [], 0, 0  # COMM_SUCCESS, but the data of a PING's status: none
            return read_tx_rx(port, dxl_id, address, length)

        def short_packet(port, txpacket):  # P2: the model number is in the PING's answer
            rx, result, error = tx_rx_packet(port, txpacket)
            if stale["left"]:
                stale["left"] -= 1
                return rx[:8], result, error  # a status packet cut before its data
            return rx, result, error

        arm.bus.open()
        if arm.protocol < 2:
            monkeypatch.setattr(ph, "readTxRx", short_read)
        else:
            monkeypatch.setattr(ph, "txRxPacket", short_packet)
        assert arm.bus.ping(1) == emu.servos[1].read("model_number")
        assert stale["left"] == 0 and arm.stats.corrupt == 1 and arm.stats.retries == 1
