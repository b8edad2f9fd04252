"""``picker hw ...``: tools for the real arm (scan, status, jog, torque) and ``bench bus``.

Thin: parse, call :mod:`picker.hardware`, print. Every tool that touches the arm goes through
:class:`picker.hardware.arm.DynamixelArm`, so it gets the same safe start, checks and
stop behaviour as the application.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from picker.cli import group
from picker.cli._rig_args import add_rig_option, fill_arm_args
from picker.cli.options import (
    float_range,
    int_range,
    positive_float,
    positive_int,
    probability,
    seed,
)
from picker.clock import WallClock
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import PickerError
from picker.hardware.ports import SDK_LATENCY_MS
from picker.interfaces import ArmStatus
from picker.paths import data_path, resolve

#: A USB latency allowance [ms] and a retry budget: a NaN latency made every wait endless.
_LATENCY = float_range(0, 1000)
_RETRIES = int_range(0, 100)


def add_arm_args(p: argparse.ArgumentParser) -> None:
    """``--servo-map``, ``--port``, ``--latency-ms``, ``--retries``: shared by the arm tools."""
    add_rig_option(p)
    p.add_argument(
        "--servo-map", help="servo map TOML (default: the rig's, else hardware/arm4.toml)"
    )
    p.add_argument(
        "--port", help="serial device (default: the rig's arm.port, else the servo map's)"
    )
    p.add_argument(
        "--latency-ms",
        type=_LATENCY,
        default=SDK_LATENCY_MS,
        help=f"USB latency allowance in status timeouts (default {SDK_LATENCY_MS:g}, the SDK's)",
    )
    p.add_argument("--retries", type=_RETRIES, default=3, help="per transaction (default 3)")


def open_arm(args: argparse.Namespace):
    """A :class:`DynamixelArm` for the parsed ``add_arm_args`` options, opened (pinged)."""
    from picker.hardware.arm import DynamixelArm

    fill_arm_args(args)  # --rig: its servo map and port, unless given
    servo_map = load_servo_map(resolve(args.servo_map, "hardware"))
    arm = DynamixelArm(servo_map, port=args.port, retries=args.retries, latency_ms=args.latency_ms)
    return arm.open()


def _parse_ids(text: str) -> list[int]:
    ids: list[int] = []
    for part in text.split(","):
        lo, dash, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi if dash else lo)
        except ValueError:
            raise PickerError(f"--ids: expected e.g. '1-6' or '1,3,5', got {text!r}") from None
        if not 0 <= a <= b <= 252:
            raise PickerError(f"--ids: IDs must be within 0..252, got {part!r}")
        ids.extend(range(a, b + 1))
    return ids


def cmd_scan(args: argparse.Namespace) -> int:
    from picker.hardware.scan import scan_bus

    found = scan_bus(
        args.port,
        bauds=args.baud,
        protocols=args.protocol,
        ids=_parse_ids(args.ids),
        latency_ms=args.latency_ms,
    )
    if args.json:
        print(json.dumps([f.__dict__ for f in found]))
        return 0
    if not found:
        print(f"no servos answered on {args.port} (bauds {args.baud}, protocols {args.protocol})")
        return 1
    print(f"{'baud':>8} {'proto':>5} {'id':>3} {'model#':>6}  model")
    for f in found:
        print(
            f"{f.baud:>8} {f.protocol:>5.1f} {f.servo_id:>3} {f.model_number:>6}  "
            f"{f.model or '(unknown)'}"
        )
    return 0


def cmd_find_port(args: argparse.Namespace) -> int:
    from picker.hardware.find_port import find_port

    port = find_port()
    print(f"the arm's port: {port}  (picker bringup --port {port} ..., or arm.port in rig.toml)")
    return 0


def _torque_line(status: ArmStatus) -> str:
    """The header: torque as the servos report it (an alarm may have switched one off)."""
    known = [s for s in status.servos if s.torque_enabled is not None]
    if not known:
        return f"torque {'on' if status.torque_enabled else 'off'}"
    on = [s for s in known if s.torque_enabled]
    if len(on) == len(known):
        return "torque on"
    if not on:
        return "torque off"
    off = ", ".join(f"{s.servo_id} ({s.name})" for s in known if not s.torque_enabled)
    return f"torque on, except on servo {off}"


def format_status(status: ArmStatus) -> str:
    """A table of one :class:`ArmStatus`: one row per servo."""
    lines = [
        _torque_line(status),
        f"{'id':>3} {'servo':<12} {'deg':>8} {'rad':>7} {'temp C':>6} {'load %':>7}  errors",
    ]
    for s in status.servos:
        pos = s.position + 0.0  # no "-0.00" for reversed joints at zero
        lines.append(
            f"{s.servo_id:>3} {s.name:<12} {math.degrees(pos):>8.2f} {pos:>7.3f} "
            f"{s.temperature_c:>6.0f} {100 * s.load:>7.1f}  {', '.join(s.errors) or '-'}"
        )
    return "\n".join(lines)


def cmd_status(args: argparse.Namespace) -> int:
    from picker.hardware.bus import PortLostError, ServoBusError

    clock = WallClock()
    with open_arm(args) as arm:
        if args.once:
            print(format_status(arm.status()))
            return 0
        while True:  # Ctrl-C ends it (the CLI turns KeyboardInterrupt into exit 130)
            try:
                text = format_status(arm.status())
            except PortLostError:
                raise  # the port itself is gone: watching further shows nothing
            except ServoBusError as e:  # a servo unplugged: say so and keep watching
                text = f"bus error: {e}"
            # Home the cursor and clear, so the table stays in place.
            sys.stdout.write("\x1b[H\x1b[2J" + text + "\n(Ctrl-C to stop)\n")
            sys.stdout.flush()
            clock.sleep(args.period)


def cmd_jog(args: argparse.Namespace) -> int:
    with open_arm(args) as arm:
        if args.joint not in arm.joint_names:
            raise PickerError(f"no joint {args.joint!r}; joints: {', '.join(arm.joint_names)}")
        i = arm.joint_names.index(args.joint)
        # The joint ends on the tick nearest its target: up to half a tick off.
        half_tick = math.degrees(arm.servo_map.joints[i].tick_rad) / 2
        if args.tol_deg < half_tick:
            raise PickerError(
                f"--tol-deg {args.tol_deg:g}: below what {args.joint} can reach "
                f"(half an encoder tick, {half_tick:.3f} deg); nothing was moved"
            )
        arm.enable()
        start = arm.read_positions()
        target = start.copy()
        target[i] = math.radians(args.deg) + (0.0 if args.absolute else start[i])
        lo, hi = arm.servo_map.lower[i], arm.servo_map.upper[i]
        if not lo <= target[i] <= hi:
            print(
                f"{args.joint}: {math.degrees(target[i]):.2f} deg is outside the limits "
                f"[{math.degrees(lo):.2f}, {math.degrees(hi):.2f}] deg; clamped",
                file=sys.stderr,
            )
        end = arm.move_to(target, tol=math.radians(args.tol_deg), timeout=args.timeout)
        print(
            f"{args.joint}: {math.degrees(start[i]):.2f} -> {math.degrees(end[i]):.2f} deg "
            f"(target {math.degrees(float(np.clip(target[i], lo, hi))):.2f})"
        )
        # Leaving the with-block stops as the servo map's on_stop says (hold or disable).
    return 0


def cmd_torque(args: argparse.Namespace) -> int:
    arm = open_arm(args)
    try:
        if args.state == "on":
            arm.enable()  # safe start: goal = present before torque on
            arm.detach()  # leave it holding, whatever on_stop says
            print("torque on (holding the present position)")
        else:
            arm.disable()
            print("torque off")
    finally:
        arm.close()
    return 0


def cmd_bench_bus(args: argparse.Namespace) -> int:
    from picker.bench.bus import run_bus_bench

    report = run_bus_bench(
        resolve(args.servo_map, "hardware"),
        cycles=args.cycles,
        drop=args.drop,
        corrupt=args.corrupt,
        seed=args.seed,
        retries=args.retries,
        latency_ms=args.latency_ms,
    )
    print(json.dumps(report))
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    hw = group(commands, "hw")

    p = hw.add_parser("scan", help="ping every ID: which servos answer, with model numbers")
    p.add_argument("--port", required=True, help="serial device")
    p.add_argument(
        "--baud", type=positive_int, nargs="+", default=[1_000_000], help="default 1000000"
    )
    p.add_argument(
        "--protocol",
        type=float,
        nargs="+",
        default=[1.0, 2.0],
        choices=[1.0, 2.0],
        help="default both",
    )
    p.add_argument("--ids", default="0-252", help="IDs to ping, e.g. '1-6' (default 0-252)")
    p.add_argument("--latency-ms", type=_LATENCY, default=SDK_LATENCY_MS)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_scan)

    p = hw.add_parser(
        "find-port",
        help="find the arm's serial port: the one that goes away when its USB adapter is unplugged",
        description=(
            "Lists the serial ports (serial.tools.list_ports), asks you to unplug the arm's "
            "USB adapter and press Enter, lists them again, then asks you to plug it back "
            "in. Exactly one port gone is the arm's (printed; exit 0). None gone or several "
            "gone is an error saying what to do (exit 2). As LeRobot's find-port."
        ),
    )
    p.set_defaults(func=cmd_find_port)

    p = hw.add_parser("status", help="live table of positions, temperatures, loads, errors")
    add_arm_args(p)
    p.add_argument("--once", action="store_true", help="print one table and exit")
    p.add_argument(
        "--period", type=float_range(0.01, 3600), default=0.2, help="seconds between updates"
    )
    p.set_defaults(func=cmd_status)

    p = hw.add_parser("jog", help="move one joint by (or to) an angle, then stop as on_stop says")
    add_arm_args(p)
    p.add_argument("--joint", required=True, help="joint name, as in the servo map")
    p.add_argument("--deg", type=float_range(-720, 720), required=True, help="degrees to move by")
    p.add_argument("--absolute", action="store_true", help="--deg is the target, not a step")
    p.add_argument(
        "--tol-deg",
        type=float_range(0, 45, lo_open=True),
        default=1.0,
        help="arrival tolerance, degrees (default 1)",
    )
    p.add_argument("--timeout", type=positive_float, default=10.0, help="seconds (default 10)")
    p.set_defaults(func=cmd_jog)

    p = hw.add_parser("torque", help="torque on (safe start, holds) or off (limp)")
    add_arm_args(p)
    p.add_argument("state", choices=["on", "off"])
    p.set_defaults(func=cmd_torque)

    p = bench.add_parser(
        "bus", help="control cycles between the driver and the emulated bus (JSON)"
    )
    p.add_argument("--cycles", type=positive_int, default=1000)
    p.add_argument("--drop", type=probability, default=0.0, help="packet drop rate (emulator)")
    p.add_argument(
        "--corrupt", type=probability, default=0.0, help="packet corrupt rate (emulator)"
    )
    p.add_argument("--seed", type=seed, default=0)
    p.add_argument(
        "--servo-map", default=str(data_path("hardware", "arm4.toml")), help="default arm4.toml"
    )
    p.add_argument("--retries", type=_RETRIES, default=3)
    p.add_argument("--latency-ms", type=_LATENCY, default=SDK_LATENCY_MS)
    p.set_defaults(func=cmd_bench_bus)
