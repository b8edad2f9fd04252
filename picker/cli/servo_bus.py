"""``picker sim servo-bus``: serve an emulated Dynamixel bus on a pseudo-terminal."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from pathlib import Path

from picker.cli import group
from picker.cli.options import int_range, positive_float, probability, seed
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import PickerError
from picker.paths import data_path, resolve
from picker.sim.servo_bus import ServoBusEmulator

_DESCRIPTION = """\
Open a pseudo-terminal and answer on it as the servos of a servo map would, in the servo
map's protocol (1.0 or 2.0): control table per model, goal positions followed at the
moving speed / profile velocity, present position, velocity, load, temperature, all
instructions including sync/bulk read and write. Every servo starts at its zero offset
(the arm at q = 0).

The first line printed is the pty's device path: give it to the driver as its serial
port, e.g. `picker hw status --port /dev/pts/7` or `--port` of any tool. Serves until
Ctrl-C (or --duration), then prints the bus counters as JSON.
"""

_EPILOG = """\
examples:
  picker sim servo-bus --link /tmp/ttyDXL
  picker sim servo-bus --servo-map hardware/arm5.toml --drop 0.01 --corrupt 0.01
  picker sim servo-bus --silent 3 --alarm 2:overload:10
"""


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    p = group(commands, "sim").add_parser(
        "servo-bus",
        help="emulated Dynamixel bus on a pseudo-terminal (hardware-in-the-loop)",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--servo-map",
        metavar="FILE",
        default=None,
        help="servo map TOML whose servos to emulate (default: hardware/arm4.toml)",
    )
    p.add_argument(
        "--link",
        metavar="PATH",
        type=Path,
        help="also make a symlink at PATH to the pty (a stable name; removed on exit)",
    )
    p.add_argument(
        "--drop",
        metavar="P",
        type=probability,
        default=0.0,
        help="probability that a status packet is not sent (default 0)",
    )
    p.add_argument(
        "--corrupt",
        metavar="P",
        type=probability,
        default=0.0,
        help="probability that one bit of a status packet is flipped (default 0)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the fault injection (default 0)")
    p.add_argument(
        "--silent",
        metavar="ID",
        type=int_range(0, 252),
        action="append",
        default=[],
        help="servo ID that answers nothing, as if unplugged (repeatable)",
    )
    p.add_argument(
        "--alarm",
        metavar="ID:NAME:SECONDS",
        action="append",
        default=[],
        help="raise alarm NAME (overload, overheating, input_voltage, ...) on servo ID "
        "after SECONDS (repeatable)",
    )
    p.add_argument(
        "--return-delay",
        metavar="COUNT",
        type=int_range(0, 254),
        help="return delay time of every servo, in 2 us counts (default: factory 250 = 500 us)",
    )
    p.add_argument(
        "--duration",
        metavar="S",
        type=positive_float,
        help="stop after S seconds (default: serve until Ctrl-C)",
    )
    p.set_defaults(func=run)


def _parse_alarm(text: str) -> tuple[int, str, float]:
    parts = text.split(":")
    try:
        sid, name, after = int(parts[0]), parts[1], float(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise PickerError(
            f"--alarm {text!r}: expected ID:NAME:SECONDS, e.g. 2:overload:10"
        ) from None
    if not (math.isfinite(after) and after >= 0):
        raise PickerError(
            f"--alarm {text!r}: SECONDS must be a finite number >= 0, got {parts[2]!r}"
        )
    return sid, name, after


def run(args: argparse.Namespace) -> int:
    path = (
        resolve(args.servo_map, "hardware")
        if args.servo_map
        else data_path("hardware", "arm4.toml")
    )
    smap = load_servo_map(path)
    if args.link is not None and not args.link.parent.is_dir():
        raise PickerError(f"--link {args.link}: folder {args.link.parent} does not exist")
    registers = {} if args.return_delay is None else {"return_delay_time": args.return_delay}
    bus = ServoBusEmulator(
        smap,
        drop=args.drop,
        corrupt=args.corrupt,
        seed=args.seed,
        link=args.link,
        registers=registers,
    )
    for text in args.alarm:
        bus.schedule_alarm(*_parse_alarm(text))  # validated here, before the pty is served
    for sid in args.silent:
        if sid not in bus.servos:
            raise PickerError(f"--silent {sid}: no servo with that ID in {path}")
        bus.servos[sid].silent = True
    # SIGTERM (a script stopping the bus) ends it like Ctrl-C: the symlink is removed.
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        with bus:
            print(bus.port, flush=True)
            models = sorted({s.model for s in bus.servos.values()})
            print(
                f"servo bus: IDs {sorted(bus.servos)} ({', '.join(models)}, protocol "
                f"{bus.protocol}) from {path}"
                + (f"; linked at {args.link}" if args.link else "")
                + "; Ctrl-C to stop",
                file=sys.stderr,
                flush=True,
            )
            deadline = None if args.duration is None else time.monotonic() + args.duration
            try:
                while deadline is None or time.monotonic() < deadline:
                    time.sleep(0.1)
            except KeyboardInterrupt:
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(json.dumps(bus.stats), flush=True)
    return 0


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
