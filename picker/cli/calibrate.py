"""``picker calibrate joints``: zero offsets and ranges by hand-guiding (torque off).

Thin: the procedure is :func:`picker.calibration.joints.calibrate_joints`.
"""

from __future__ import annotations

import argparse
import math

from picker.cli import group
from picker.cli.hw import add_arm_args, open_arm


def cmd_joints(args: argparse.Namespace) -> int:
    from picker.calibration.joints import calibrate_joints, write_calibration

    with open_arm(args) as arm:
        print("Torque goes off: hold the arm. Ctrl-C aborts without writing anything.")
        results = calibrate_joints(
            arm,
            input,
            joints=args.joint or None,
            margin_rad=math.radians(args.margin_deg),
        )
    for r in results:
        lo, hi = (math.degrees(v) for v in r.limits_rad)
        print(
            f"{r.name:<12} zero {r.zero_offset_ticks:>5} ticks   limits [{lo:7.2f}, {hi:7.2f}] deg"
        )
    new, backup = write_calibration(arm.servo_map, results, args.output)
    print(f"wrote {new.path}" + (f" (previous kept as {backup})" if backup else ""))
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    cal = group(commands, "calibrate")
    p = cal.add_parser(
        "joints", help="record joint zero offsets and ranges by hand-guiding, torque off"
    )
    add_arm_args(p)
    p.add_argument("--joint", action="append", help="only this joint (repeatable)")
    p.add_argument(
        "--margin-deg", type=float, default=3.0, help="kept clear of each end (default 3)"
    )
    p.add_argument("--output", help="write here instead of over the servo map")
    p.set_defaults(func=cmd_joints)
