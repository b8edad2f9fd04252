"""``picker bench soak``: sorting tasks with faults injected at random moments, resumed."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from picker.cli.options import add_task_bench_options


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "soak",
        help="fault soak: tasks with a random fault each, resumed (JSON: unhandled, "
        "limit violations, lost reports, blocks_placed_rate)",
        description=(
            "N sorting tasks (3 classes x 2 blocks, as bench pick), each with one fault at a "
            "random moment, the kinds in turn: servo alarm mid-move, the port lost and back "
            "(--hil), a frozen camera, a block knocked out of the gripper, fiducials covered, "
            "SIGTERM. After the fault the run is resumed from its report (as picker run "
            "--resume) until it ends DONE (at most 3 resumes). Scored on the simulator's "
            "truth; the arm's true joint angles are checked against the limits and the "
            "table margin at every step. Progress on stderr; one JSON object on stdout."
        ),
    )
    add_task_bench_options(b, "tasks", 50)
    b.add_argument(
        "--log", metavar="FILE.jsonl", help="one JSON line per finished task (for --resume)"
    )
    b.add_argument("--resume", action="store_true", help="continue the soak whose --log is given")
    b.set_defaults(func=cmd_bench_soak)


def cmd_bench_soak(args: argparse.Namespace) -> int:
    from picker.errors import PickerError

    if args.resume and not args.log:
        raise PickerError("--resume needs --log FILE.jsonl (the soak to continue)")
    log = Path(args.log) if args.log else None
    if log is not None and log.exists() and not args.resume:
        raise PickerError(f"--log {log} exists: add --resume to continue it, or remove it")
    from picker.bench.soak import bench_soak

    out = bench_soak(
        args.tasks, args.seed, args.arm, args.hil, args.detector, log=log, resume=args.resume
    )
    print(json.dumps(out))
    return 0
