"""``picker calibrate joints | camera | check | hand-eye``.

Thin: the procedures are :mod:`picker.calibration` (joints, intrinsics, check, hand_eye);
where the views come from (a folder, the simulator, a live camera) is
:mod:`picker.cli._calibration_sources`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from picker.cli import group
from picker.cli._calibrate_hand_eye import add_hand_eye_parser
from picker.cli._calibration_args import (
    add_board_args,
    board_from_args,
    check_not_an_input,
    check_outputs,
    progress_log,
)
from picker.cli._rig_args import add_rig_option, fill_arm_args, fill_camera_args
from picker.cli.hw import add_arm_args, open_arm
from picker.cli.options import float_range, int_range, seed
from picker.errors import OutputError
from picker.fileio import check_destination, check_folder

#: The most views a capture collects (a calibration needs 10-40; the simulator tries 40
#: arm poses per view wanted, so a huge number would plan for hours).
MAX_VIEWS = 500


def cmd_joints(args: argparse.Namespace) -> int:
    from picker.calibration.joints import calibrate_joints, check_request, write_calibration
    from picker.dynamixel.servo_map import load_servo_map
    from picker.paths import resolve

    fill_arm_args(args)  # --rig: its servo map (written back there) and port, unless given
    # Checked before the arm is touched: a bad destination must not cost the procedure.
    target = args.output or resolve(args.servo_map, "hardware")
    check_destination(target, (".toml",), what="--output" if args.output else "--servo-map")
    smap = load_servo_map(resolve(args.servo_map, "hardware"))
    check_request(smap, args.joint, math.radians(args.margin_deg))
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


def cmd_camera(args: argparse.Namespace) -> int:
    from picker.calibration import intrinsics as cal
    from picker.calibration.report import format_intrinsics, format_views
    from picker.cli import _calibration_sources as src

    fill_camera_args(args)  # --rig: its camera.device, unless --device is given
    check_outputs(args)
    if (args.sim or args.live) and args.min_views > args.views:
        raise OutputError(
            f"--min-views {args.min_views} is more than the {args.views} --views the capture "
            "keeps: it could never calibrate"
        )
    board = board_from_args(args, sim=args.sim)
    log = progress_log(args)
    truth = None
    if args.sim or args.live:
        # kept frames go to --save-images as they are kept: Ctrl-C loses none of them
        save_to = Path(args.save_images) if args.save_images else None
        if args.sim:
            sess = src.sim_capture(
                board, wanted=args.views, seed=args.seed, log=log, save_to=save_to
            )
            views, truth = sess.views, sess.true_camera
        else:
            views = src.live_capture(
                board, args.device, wanted=args.views, log=log, save_to=save_to
            )
        records = [v.record for v in views]
        size = (views[0].image.shape[1], views[0].image.shape[0]) if views else (0, 0)
    else:
        paths = cal.list_images(args.images)

        def progress(i: int, rec: cal.ViewRecord) -> None:
            log(f"[{i + 1}/{len(paths)}] {rec.name}: {rec.reason or 'board found'}")

        records, found_size = cal.detect_views(cal.read_images(paths), board, progress=progress)
        size = found_size or (0, 0)
    try:
        result = cal.calibrate_intrinsics(
            records,
            size,
            board,
            model=args.model,
            fix_aspect=args.fix_aspect,
            min_views=args.min_views,
        )
    except cal.TooFewViewsError as e:
        print(format_views(e.views), file=sys.stderr if args.json else sys.stdout)
        raise
    out = result.to_json()
    if truth is not None:
        out["truth"] = {n: getattr(truth, n) for n in ("fx", "fy", "cx", "cy")}
        out["error_percent"] = {
            n: 100 * (getattr(result.camera, n) - getattr(truth, n)) / getattr(truth, n)
            for n in ("fx", "fy", "cx", "cy")
        }
    if args.json:
        print(json.dumps(out, indent=None))
    else:
        print(format_intrinsics(result))
        if truth is not None:
            errs = ", ".join(f"{n} {v:+.3f} %" for n, v in out["error_percent"].items())
            print(f"against the simulator's true camera: {errs}")
    if args.out:
        bak = cal.save_result(result, args.out, args.format)
        log(f"wrote {args.out} ({args.format})" + (f"; previous kept as {bak}" if bak else ""))
    else:
        log("no --out: nothing written")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from picker.calibration.check import check_calibration
    from picker.camera import load_camera

    check_folder(args.out, what="--out")
    check_not_an_input(args.out, "--out", {"--images": args.images}, folder=True)
    board = board_from_args(args, sim=False)
    camera = load_camera(args.calibration)
    report = check_calibration(camera, args.images, board, args.out, log=progress_log(args))
    print(report.summary())
    print(f"figures in {args.out} (summary: {report.summary_path})")
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    cal = group(commands, "calibrate")
    p = cal.add_parser(
        "camera",
        help="camera intrinsics from board images (a folder, --live or --sim)",
        description=(
            "Calibrate the camera's intrinsics from views of a chessboard or ChArUco board. "
            "Every image is listed: used, or rejected and why (pattern not found, blurred, "
            "outlier RMS); then the RMS, the parameters with standard deviations, and the "
            "coverage of the image. Fewer than --min-views usable views: nothing is written. "
            "--sim moves the simulated arm's camera over a board on the table and compares "
            "the result with the simulator's true camera; --live keeps frames of a live "
            "camera that show the board sharp and from a new pose (progress as ROS's "
            "camera_calibration shows it)."
        ),
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="folder of board images")
    src.add_argument("--live", action="store_true", help="capture from --device")
    src.add_argument("--sim", action="store_true", help="capture with the simulated arm")
    p.add_argument(
        "--device", help="camera for --live (index, video, folder; default: the rig's, else 0)"
    )
    add_rig_option(p)
    add_board_args(p, "Default chessboard 9x6, ChArUco 7x5 (--sim: 9x7).")
    p.add_argument("--fix-aspect", action="store_true", help="one focal length (fx = fy)")
    p.add_argument(
        "--model",
        type=int,
        choices=(5, 8),
        default=5,
        help="distortion coefficients: 5 (plumb_bob) or 8 (rational)",
    )
    p.add_argument(
        "--views", type=int_range(1, MAX_VIEWS), default=20, help="views to collect (--live/--sim)"
    )
    p.add_argument(
        "--min-views", type=int_range(3), default=8, help="refuse below this (default 8)"
    )
    p.add_argument("--seed", type=seed, default=1, help="--sim: world and lighting seed")
    p.add_argument("--save-images", help="--live/--sim: write the kept frames here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--format", choices=("opencv", "ros"), default="opencv", help="file format")
    p.add_argument("--out", help="camera file to write, e.g. calibration/NAME.yaml")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_camera)

    p = cal.add_parser(
        "check",
        help="draw detected vs reprojected corners, undistorted images, a summary figure",
        description=(
            "For each image: the board's detected corners against those reprojected through "
            "the calibration (after solvePnP), and an undistorted copy; plus one summary "
            "figure with per-view RMS bars and the residual vectors over the image."
        ),
    )
    p.add_argument("--calibration", required=True, help="camera file (OpenCV or ROS YAML)")
    p.add_argument("--images", required=True, help="folder of board images")
    add_board_args(p, "Default 9x6.")
    p.add_argument("--out", required=True, help="folder for the figures")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_check)

    add_hand_eye_parser(cal)

    p = cal.add_parser(
        "joints", help="record joint zero offsets and ranges by hand-guiding, torque off"
    )
    add_arm_args(p)
    p.add_argument("--joint", action="append", help="only this joint (repeatable)")
    p.add_argument(
        "--margin-deg",
        type=float_range(0, 45),
        default=3.0,
        help="kept clear of each end (default 3)",
    )
    p.add_argument("--output", help="write here instead of over the servo map")
    p.set_defaults(func=cmd_joints)
