"""``picker bench track --target block``: the options and the command of the moving-block
bench (:mod:`picker.bench.track_block`); ``bench track`` itself (the railway) is registered
by :mod:`picker.cli.servo`, which adds these options and hands ``--target block`` here.
Thin: parse, call, print JSON."""

from __future__ import annotations

import argparse
import json

from picker.cli.options import float_range
from picker.errors import PickerError
from picker.paths import resolve

TARGETS = ("railway", "block")
DEFAULT_DURATION_S = 6.0


def add_block_options(b: argparse.ArgumentParser) -> None:
    """``--target``, and the options only ``--target block`` reads."""
    b.add_argument(
        "--target",
        choices=TARGETS,
        default="railway",
        help="railway: the free-flying camera on a scenario (--scenario); block: the arm's "
        "camera on one block on a moving table (--scene, --arm, --duration; --speed: the "
        "block's, default 0.01 m/s) (default: %(default)s)",
    )
    b.add_argument("--arm", help="--target block: arm description in hardware/ (default: arm4)")
    b.add_argument(
        "--scene",
        metavar="FILE.toml",
        help="--target block: the moving table (default: turntable.toml; belt.toml a belt)",
    )
    b.add_argument(
        "--duration",
        type=float_range(0.5, 60),
        default=DEFAULT_DURATION_S,
        metavar="S",
        help="--target block: how long each trial tracks [sim s] (default: %(default)s)",
    )


def block_target(args: argparse.Namespace) -> bool:
    """Whether ``bench track`` runs on a moving block (``--target block``).

    Raises:
        PickerError: an option of one target given with the other.
    """
    if args.target == "block":
        if args.scenario is not None or args.ki is not None:
            raise PickerError("--target block tracks on --scene, without --scenario or --ki")
        return True
    given = [o for o, v in (("--arm", args.arm), ("--scene", args.scene)) if v is not None]
    if given or args.duration != DEFAULT_DURATION_S:
        raise PickerError(
            f"{(given or ['--duration'])[0]} is for --target block (the railway runs its "
            "scenario's steps)"
        )
    return False


def cmd_bench_track_block(args: argparse.Namespace) -> int:
    from picker.bench.track_block import bench_track_block

    result = bench_track_block(
        args.law, speed=0.01 if args.speed is None else args.speed, trials=args.trials,
        seed=args.seed, scene=resolve(args.scene, "sim") if args.scene else None,
        arm=args.arm, duration=args.duration, tol_px=args.tol_px, noise_px=args.noise,
    )  # fmt: skip
    print(json.dumps(result))
    return 0
