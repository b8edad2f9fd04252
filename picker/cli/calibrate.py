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
from picker.cli.hw import add_arm_args, open_arm
from picker.cli.options import float_range, int_range, positive_float, positive_int, seed
from picker.fileio import check_destination, check_folder


def cmd_joints(args: argparse.Namespace) -> int:
    from picker.calibration.joints import calibrate_joints, check_request, write_calibration
    from picker.dynamixel.servo_map import load_servo_map
    from picker.paths import resolve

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


def _board(args: argparse.Namespace, sim: bool):
    from picker.calibration.boards import Board, parse_size
    from picker.cli._calibration_sources import SIM_CHARUCO, SIM_CHESSBOARD

    if args.pattern == "charuco":
        d_cols, d_rows, d_sq, d_mk = SIM_CHARUCO if sim else (7, 5, 0.025, 0.019)
        cols, rows = parse_size(args.size) if args.size else (d_cols, d_rows)
        return Board.charuco(cols, rows, args.square or d_sq, args.marker or d_mk, args.dictionary)
    d_cols, d_rows, d_sq = SIM_CHESSBOARD if sim else (9, 6, 0.025)
    cols, rows = parse_size(args.size) if args.size else (d_cols, d_rows)
    return Board.chessboard(cols, rows, args.square or d_sq)


def _check_outputs(args: argparse.Namespace) -> None:
    """Destinations checked before the capture: a bad --out must not cost the views."""
    if args.out:
        check_destination(args.out, (".yaml", ".yml"), what="--out")
    if getattr(args, "save_images", None):
        check_folder(args.save_images, what="--save-images")


def _log(args: argparse.Namespace):
    from picker.cli._calibration_sources import stderr

    return stderr if not getattr(args, "quiet", False) else (lambda msg: None)


def cmd_camera(args: argparse.Namespace) -> int:
    from picker.calibration import intrinsics as cal
    from picker.calibration.report import format_intrinsics, format_views
    from picker.cli import _calibration_sources as src

    _check_outputs(args)
    board = _board(args, sim=args.sim)
    log = _log(args)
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
    board = _board(args, sim=False)
    camera = load_camera(args.calibration)
    report = check_calibration(camera, args.images, board, args.out, log=_log(args))
    print(report.summary())
    print(f"figures in {args.out} (summary: {report.summary_path})")
    return 0


def cmd_hand_eye(args: argparse.Namespace) -> int:
    from picker.calibration import hand_eye as he
    from picker.calibration import intrinsics as cal
    from picker.calibration.mount import CameraMount, save_mount
    from picker.calibration.report import format_hand_eye
    from picker.camera import load_camera, sim_camera
    from picker.cli import _calibration_sources as src
    from picker.errors import PickerError

    _check_outputs(args)
    board = _board(args, sim=args.sim)
    log = _log(args)
    reference, ref_name = None, ""
    if args.sim:
        sess = src.sim_capture(board, wanted=args.views, seed=args.seed, log=log)
        camera = load_camera(args.calibration) if args.calibration else sim_camera()
        views, fk, parent = sess.views, sess.fk_parent, sess.parent
        reference, ref_name = sess.T_parent_camera, "the simulator's true camera mount"
        names = [v.record.name for v in views]
        dets = [v.record.detection for v in views]
        T_flange = [fk(v.extra["q"]) for v in views]
    elif args.live:
        if not args.calibration:
            raise PickerError("--live needs --calibration (the camera's intrinsics)")
        camera = load_camera(args.calibration)
        views, fk, parent = src.live_arm_views(board, args.device, lambda: open_arm(args), log)
        names = [v.record.name for v in views]
        dets = [v.record.detection for v in views]
        T_flange = [fk(v.extra["q"]) for v in views]
    else:
        if not (args.images and args.poses and args.calibration):
            raise PickerError("hand-eye needs --images, --poses and --calibration (or --sim)")
        paths = cal.list_images(args.images)
        pose_dir = Path(args.poses)
        if not pose_dir.is_dir():
            raise PickerError(f"{pose_dir}: not a folder of pose files")
        pose_files = sorted(
            (p for p in pose_dir.iterdir() if p.suffix.lower() in (".yaml", ".yml")),
            key=cal.natural_key,
        )
        pairs = he.pair_by_number([p.name for p in paths], [p.name for p in pose_files])
        img0 = cal.read_image(paths[0])[0]
        camera = load_camera(
            args.calibration,
            expect_size=None if img0 is None else (img0.shape[1], img0.shape[0]),
        )
        records, _ = cal.detect_views(
            cal.read_images(paths), board, expect_size=camera.size, max_edge_width_px=math.inf
        )
        names, dets, T_flange = [], [], []
        for rec, (_, pose_name) in zip(records, pairs, strict=True):
            if rec.detection is None:
                log(f"{rec.name}: skipped, {rec.reason}")
                continue
            names.append(rec.name)
            dets.append(rec.detection)
            T_flange.append(he.load_pose_file(pose_dir / pose_name))
        parent = args.parent or "flange"
    T_board, rms, keep = [], [], []
    for i, d in enumerate(dets):
        if d is None:
            continue
        T, r = he.board_pose(d, camera)
        if r > args.max_pnp_rms:
            log(f"{names[i]}: skipped, the board pose fits with RMS {r:.2f} px (wrong --size?)")
            continue
        keep.append(i)
        T_board.append(T)
        rms.append(r)
    names, T_flange = [names[i] for i in keep], [T_flange[i] for i in keep]
    if len(keep) < 3 <= len(dets):
        raise PickerError(
            f"only {len(keep)} of {len(dets)} views give a board pose that fits (reprojection "
            f"RMS <= {args.max_pnp_rms:g} px): check --size (inner corners), --square and "
            "--calibration"
        )
    result = he.calibrate_hand_eye(
        T_flange,
        T_board,
        args.method,
        names,
        max_pair_deg=args.max_residual_deg,
        max_pair_mm=args.max_residual_mm,
    )
    result.pnp_rms_px = rms
    out = result.to_json()
    if reference is not None:
        mm, deg = he.compare_poses(result.T_flange_camera, reference)
        out["truth"] = {
            "translation_m": [float(v) for v in reference[:3, 3]],
            "rotation_thetau_rad": [float(v) for v in he.pose_to_vector(reference)[3:]],
            "error_mm": mm,
            "error_deg": deg,
        }
    print(json.dumps(out) if args.json else format_hand_eye(result, reference, ref_name))
    if args.out:
        info = {k: out[k] for k in ("method", "residual_deg", "residual_mm", "views")}
        mount = CameraMount(parent, result.T_flange_camera, "camera", info)
        bak = save_mount(mount, args.out, comment="picker calibrate hand-eye: camera mount")
        log(f"wrote {args.out}" + (f"; previous kept as {bak}" if bak else ""))
    return 0


def _board_args(p: argparse.ArgumentParser, default_help: str) -> None:
    p.add_argument(
        "--pattern",
        choices=("chessboard", "charuco"),
        default="chessboard",
        help="board type (default chessboard)",
    )
    p.add_argument(
        "--size",
        help=f"COLSxROWS: chessboard inner corners, ChArUco squares. {default_help}",
    )
    p.add_argument(
        "--square",
        type=positive_float,
        help="square side [m] (default 0.025; --sim: 0.018)",
    )
    p.add_argument(
        "--marker",
        type=positive_float,
        help="ChArUco marker side [m] (default 0.019; --sim: 0.0135)",
    )
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco ArUco dictionary")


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
    p.add_argument("--device", default="0", help="camera for --live (index, video, folder)")
    _board_args(p, "Default chessboard 9x6, ChArUco 7x5 (--sim: 9x7).")
    p.add_argument("--fix-aspect", action="store_true", help="one focal length (fx = fy)")
    p.add_argument(
        "--model",
        type=int,
        choices=(5, 8),
        default=5,
        help="distortion coefficients: 5 (plumb_bob) or 8 (rational)",
    )
    p.add_argument("--views", type=positive_int, default=20, help="views to collect (--live/--sim)")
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
    _board_args(p, "Default 9x6.")
    p.add_argument("--out", required=True, help="folder for the figures")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_check)

    p = cal.add_parser(
        "hand-eye",
        help="eye-in-hand: the camera's mount on the flange (images + flange poses, or --sim)",
        description=(
            "Eye-in-hand calibration: board poses (solvePnP) and flange poses (pose files "
            "like ViSP's rPe*.yaml: tx ty tz tux tuy tuz, or the arm's forward kinematics "
            "with --sim / --live) into cv2.calibrateHandEye. Reports the mount and the "
            "rotation and translation residuals over all pose pairs; --out writes the mount "
            "file the rig loads in place of the URDF's nominal one."
        ),
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--images", help="folder of board images (img1.png ...)")
    src.add_argument("--sim", action="store_true", help="capture with the simulated arm")
    src.add_argument("--live", action="store_true", help="real arm (--port) and --device")
    p.add_argument("--poses", help="folder of flange pose files paired by number (rPe1.yaml)")
    p.add_argument("--calibration", help="camera file (--sim: default the sim's true camera)")
    p.add_argument("--device", default="0", help="camera for --live")
    _board_args(p, "Default chessboard 9x6, ChArUco 7x5 (--sim: 9x7).")
    p.add_argument(
        "--method",
        choices=("park", "horaud", "tsai", "andreff", "daniilidis"),
        default="park",
        help="solver (default park)",
    )
    p.add_argument("--parent", help="name of the flange link in the mount file")
    p.add_argument(
        "--max-pnp-rms",
        type=positive_float,
        default=2.0,
        help="skip views whose board pose reprojects worse than this [px] (default 2)",
    )
    p.add_argument(
        "--max-residual-deg",
        type=positive_float,
        default=5.0,
        help="refuse when any pose pair's rotation residual exceeds this [deg] (default 5)",
    )
    p.add_argument(
        "--max-residual-mm",
        type=positive_float,
        default=50.0,
        help="refuse when any pose pair's translation residual exceeds this [mm] (default 50)",
    )
    p.add_argument("--views", type=positive_int, default=20, help="--sim: views to collect")
    p.add_argument("--seed", type=seed, default=1, help="--sim: world and lighting seed")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="mount file to write, e.g. calibration/camera_mount.yaml")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_arm_args(p)
    p.set_defaults(func=cmd_hand_eye)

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
