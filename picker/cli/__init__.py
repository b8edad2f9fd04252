"""The ``picker`` command. Thin: parse arguments, call library functions, print results.

Every module in this package that defines ``register(commands, bench)`` is a command
group, found by discovery (so a module only counts once it exists). It adds its
subcommands with ``group(commands, "sim")`` (the ``picker sim ...`` subparsers, made once and
shared by every module that adds to that group) and its benchmarks to ``bench``. Library
errors (:class:`picker.errors.PickerError`) and OS errors (a file, a port, a camera) become
one-line messages and exit code 2 (``--debug`` adds the traceback); nothing else is caught,
so real bugs still show their traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import shlex
import sys
import traceback
from collections.abc import Sequence

# imported first of the package's modules: from here Ctrl-C exits 130 with no traceback
from picker.cli._startup import command_starts, guard_startup
from picker.errors import PickerError

#: Preferred --help order of the command-group modules; others follow alphabetically.
GROUPS: tuple[str, ...] = (
    "run",
    "bringup",
    "sim",
    "servo_bus",
    "fiducials",
    "detector",
    "servo",
    "hw",
    "calibrate",
    "camera",
)


_GROUP_HELP = {
    "sim": "the simulated world: render frames, run the emulated servo bus",
    "hw": "tools for the real arm: scan the bus, status, jog, torque",
    "calibrate": "calibration: camera intrinsics, hand-eye mount, joint zero offsets",
    "camera": "the real camera: list devices, check fps, drops and latency",
    "servo": "visual servoing: free-flying camera simulator, alignment, teaching s*",
    "detector": "the block detector: synthetic data, training, evaluation, prediction",
}


def group(commands: argparse._SubParsersAction, name: str) -> argparse._SubParsersAction:
    """The subparsers of ``picker NAME ...``, created on first use and shared afterwards."""
    cache = commands.__dict__.setdefault("_picker_groups", {})
    if name not in cache:
        p = commands.add_parser(name, help=_GROUP_HELP.get(name, name))
        cache[name] = p.add_subparsers(dest=f"{name}_command", metavar="COMMAND", required=True)
    return cache[name]


def _group_modules() -> list[str]:
    found = {m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")}
    return [n for n in GROUPS if n in found] + sorted(found - set(GROUPS))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="picker",
        description=(
            "Vision-guided pick-and-place for a desktop Dynamixel arm with an eye-in-hand "
            "camera: simulation, calibration, detection, visual servoing and the arm driver."
        ),
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, also show the traceback (anywhere on the command line)",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    bench_parser = commands.add_parser(
        "bench", help="benchmarks that print JSON (speed and accuracy targets)"
    )
    bench = bench_parser.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name in _group_modules():
        module = importlib.import_module(f"picker.cli.{name}")
        if hasattr(module, "register"):
            module.register(commands, bench)
    return parser


def _os_message(e: OSError) -> str:
    """``"path: No such file or directory"``: an OS error as one line."""
    problem = e.strerror or str(e) or type(e).__name__
    name = e.filename if e.filename is not None else None
    return f"{name}: {problem}" if name is not None else problem


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``picker`` command; returns the exit code.

    A :class:`~picker.errors.PickerError` or an ``OSError`` is one line on stderr and exit
    code 2 (``--debug``, anywhere on the line, adds the traceback); Ctrl-C is 130, and
    SIGTERM 143 where the command turns it into :class:`~picker.task.interrupts.Terminated`.
    """
    args_in = list(sys.argv[1:] if argv is None else argv)
    # --debug may follow the subcommand too ("picker sim render --debug"): take it out first.
    debug = "--debug" in args_in
    args_in = [a for a in args_in if a != "--debug"]
    guard_startup()
    try:
        parser = build_parser()
        args = parser.parse_args(args_in)
        # what was asked, for records (a set's info): main's argv, not the process's
        args.command_line = shlex.join(["picker", *args_in])
    finally:
        command_starts()
    try:
        return int(args.func(args) or 0)
    except PickerError as e:
        return _fail(str(e), debug)
    except BrokenPipeError:
        # The reader went away (`picker ... | head`): not an error worth a message.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as e:
        return _fail(_os_message(e), debug)
    except EOFError:
        return _fail("the input ended before the command had what it asked for", debug)
    except KeyboardInterrupt as e:
        from picker.task.interrupts import EXIT_TERMINATED, Terminated

        if isinstance(e, Terminated):
            print("picker: terminated (SIGTERM)", file=sys.stderr)
            return EXIT_TERMINATED
        print("picker: interrupted", file=sys.stderr)
        return 130


def _fail(message: str, debug: bool) -> int:
    if debug:
        traceback.print_exc()
    print(f"picker: error: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
