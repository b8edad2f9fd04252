"""The ``picker`` command. Thin: parse arguments, call library functions, print results.

Each command group lives in its own module here and exposes ``register(commands, bench)``,
adding its subcommands to the top-level ``commands`` subparsers and its benchmarks to
``bench``. Library errors (:class:`picker.errors.PickerError`) become one-line messages and
exit code 2; nothing else is caught, so real bugs still show their traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from picker.errors import PickerError

#: Command-group modules under picker.cli, in --help order.
GROUPS: tuple[str, ...] = ("sim",)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="picker",
        description=(
            "Vision-guided pick-and-place for a desktop Dynamixel arm with an eye-in-hand "
            "camera: simulation, calibration, detection, visual servoing and the arm driver."
        ),
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    bench_parser = commands.add_parser(
        "bench", help="benchmarks that print JSON (speed and accuracy targets)"
    )
    bench = bench_parser.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name in GROUPS:
        importlib.import_module(f"picker.cli.{name}").register(commands, bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except PickerError as e:
        print(f"picker: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("picker: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
