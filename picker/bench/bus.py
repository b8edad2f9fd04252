"""``picker bench bus``: control cycles between the driver and the emulated bus, timed.

The emulator (:mod:`picker.sim.servo_bus`) answers on a real pseudo-terminal and the driver
talks to it through the SDK and pyserial, exactly as to the real arm. One cycle is what the
control loop does: one Sync Write of every goal, then one Sync/Bulk Read of every servo's
present position, load, temperature and error status (:meth:`DynamixelArm.command_positions`).
With fault injection the emulator drops or corrupts packets; the driver's retries and fault
counters are reported next to what the emulator says it injected.

Baseline, from the same run: the wire time of the cycles' packets at the servo map's baud
rate, every instruction and status byte the emulator saw on the line during the timed
cycles, 10 bits a byte (``wire_ms_per_cycle``), and ``bus_ratio`` = ``cycle_ms_median /
wire_ms_per_cycle``: how far the measured cycle is from what the wire alone takes. Machines
differ in speed; the ratio travels between them better than the milliseconds do (on a
pseudo-terminal the wire takes no time, so the ratio is the host's and the emulator's
overhead in units of the real bus's cost).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from picker.clock import WallClock
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import PickerError
from picker.hardware.arm import DynamixelArm
from picker.hardware.ports import SDK_LATENCY_MS

if TYPE_CHECKING:
    from picker.sim.servo_bus import ServoBusEmulator

#: Bits on the line per byte: start bit, 8 data bits, stop bit.
_BITS_PER_BYTE = 10


def run_bus_bench(
    servo_map_path: str | Path,
    *,
    cycles: int = 1000,
    drop: float = 0.0,
    corrupt: float = 0.0,
    seed: int = 0,
    retries: int = 3,
    latency_ms: float = SDK_LATENCY_MS,
    amplitude_rad: float = 0.3,
) -> dict[str, Any]:
    """Run ``cycles`` control cycles against a freshly started emulator; return the report.

    The joints follow a slow sine (``amplitude_rad``, within each joint's limits) so the
    goals change every cycle. A cycle that fails after its retries is counted in ``errors``
    and the arm is enabled again, so a bad link shows up as numbers, not as a crash.

    Returns:
        A JSON-ready dict: ``cycles``, ``cycles_per_s``, ``cycle_ms_median``,
        ``cycle_ms_p99``, the baseline ``wire_ms_per_cycle`` and ``bus_ratio`` (see the
        module docstring), ``retries``, ``errors``, plus the driver's fault counts
        (``faults``), the emulator's own counts (``emulator``) and the setup.
    """
    from picker.sim.servo_bus import (
        ServoBusEmulator,
    )  # the bench needs the emulator, the driver not

    if cycles < 1:
        raise PickerError(f"--cycles must be >= 1, got {cycles}")
    for name, p in (("drop", drop), ("corrupt", corrupt)):
        if not 0.0 <= p < 1.0:
            raise PickerError(f"--{name} must be in [0, 1), got {p}")
    servo_map = load_servo_map(servo_map_path)
    lower, upper = servo_map.lower, servo_map.upper
    centre = np.clip(0.0, lower, upper)
    amp = np.minimum(amplitude_rad, np.minimum(upper - centre, centre - lower) * 0.9)
    with ServoBusEmulator(servo_map, drop=drop, corrupt=corrupt, seed=seed) as emu:
        arm = DynamixelArm(servo_map, port=emu.port, retries=retries, latency_ms=latency_ms)
        with arm:
            run = _run_cycles(arm, emu, cycles, centre, amp)
        emu_stats = _stats_dict(emu.stats)
    times, errors, error_kinds, wall, wire_bytes, stats = run
    ms = np.array(times) * 1e3
    baud = servo_map.servos[0].baud
    wire_ms = wire_bytes / cycles * _BITS_PER_BYTE / baud * 1e3
    median = float(np.median(ms))
    return {
        "cycles": cycles,
        "cycles_per_s": round(cycles / wall, 1),
        "cycle_ms_median": round(median, 3),
        "cycle_ms_p99": round(float(np.percentile(ms, 99)), 3),
        "wire_ms_per_cycle": round(wire_ms, 3),
        "bus_ratio": round(median / wire_ms, 3),
        "wire_bytes_per_cycle": round(wire_bytes / cycles, 1),
        "baud": baud,
        "retries": stats["retries"],
        "errors": errors,
        "error_kinds": error_kinds,
        "faults": {k: stats[k] for k in ("timeouts", "corrupt", "tx_failures", "lost_writes")},
        "failures": stats["failures"],
        "emulator": emu_stats,
        "servo_map": str(servo_map.path),
        "protocol": servo_map.joints[0].protocol,
        "servos": len(servo_map.servos),
        "drop": drop,
        "corrupt": corrupt,
        "seed": seed,
        "retries_allowed": retries,
        "latency_ms": latency_ms,
    }


def _run_cycles(
    arm: DynamixelArm, emu: ServoBusEmulator, cycles: int, centre: np.ndarray, amp: np.ndarray
) -> tuple[list[float], int, dict[str, int], float, int, dict[str, int]]:
    """Enable, then time ``cycles`` control cycles along a slow sine around ``centre``.

    Returns:
        (cycle times [s], failed cycles, failures by error type, wall time [s], bytes on
        the line during the cycles, the driver's fault counts).
    """
    clock = WallClock()
    times: list[float] = []
    errors = 0
    error_kinds: dict[str, int] = {}
    arm.enable()
    bytes_before = emu.stats["bytes_in"] + emu.stats["bytes_out"]
    t_start = clock.now()
    for k in range(cycles):
        q = centre + amp * math.sin(2 * math.pi * k / 200.0)
        t0 = clock.now()
        try:
            arm.command_positions(q)
        except PickerError as e:
            errors += 1
            error_kinds[type(e).__name__] = error_kinds.get(type(e).__name__, 0) + 1
            _re_enable(arm)
        times.append(clock.now() - t0)
    wall = clock.now() - t_start
    wire_bytes = emu.stats["bytes_in"] + emu.stats["bytes_out"] - bytes_before
    return times, errors, error_kinds, wall, wire_bytes, arm.stats.as_dict()


def _re_enable(arm: DynamixelArm, attempts: int = 5) -> None:
    """After a failed cycle, safe-start the arm again (the link may fail on the way too)."""
    for _ in range(attempts):
        try:
            arm.enable()
            return
        except PickerError:
            continue
    raise PickerError(f"bench: could not enable the arm again after {attempts} tries")


def _stats_dict(stats: dict[str, int] | None) -> dict[str, int]:
    """The emulator's counters as plain JSON."""
    return dict(stats or {})
