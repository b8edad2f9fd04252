"""``picker calibrate hand-eye``: gather (board detection, flange pose) views from a folder
with pose files, the simulated arm or the hand-guided real arm; fit the board poses; solve
for the mount; report and write it.

Kept apart from :mod:`picker.cli.calibrate` (which registers it) for its size.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from picker.cli._calibration_args import (
    add_board_args,
    board_from_args,
    check_outputs,
    progress_log,
)
from picker.cli._rig_args import fill_camera_args
from picker.cli.hw import add_arm_args, open_arm
from picker.cli.options import int_range, positive_float, seed

if TYPE_CHECKING:
    from picker.calibration.boards import BoardDetection
    from picker.camera import CameraModel

#: The most views a --sim capture collects (see picker.cli.calibrate.MAX_VIEWS).
MAX_VIEWS = 500


@dataclass
class HandEyeViews:
    """What the views give: each one's name, board detection and flange pose, the camera
    that saw them, the mount's parent link, and (simulator) the true mount to compare."""

    camera: CameraModel
    names: list[str]
    detections: list[BoardDetection | None]
    T_flange: list[np.ndarray]
    parent: str
    reference: np.ndarray | None = None
    reference_name: str = ""


def _sim_views(args: argparse.Namespace, board, log) -> HandEyeViews:
    from picker.camera import load_camera, sim_camera
    from picker.cli import _calibration_sources as src

    sess = src.sim_capture(board, wanted=args.views, seed=args.seed, log=log)
    camera = load_camera(args.calibration) if args.calibration else sim_camera()
    views = sess.views
    return HandEyeViews(
        camera,
        [v.record.name for v in views],
        [v.record.detection for v in views],
        [sess.fk_parent(v.extra["q"]) for v in views],
        sess.parent,
        sess.T_parent_camera,
        "the simulator's true camera mount",
    )


def _live_views(args: argparse.Namespace, board, log) -> HandEyeViews:
    from picker.camera import load_camera
    from picker.cli import _calibration_sources as src
    from picker.errors import PickerError

    fill_camera_args(args, "calibration")  # --rig: its camera and intrinsics, unless given
    if not args.calibration:
        raise PickerError("--live needs --calibration (the camera's intrinsics)")
    camera = load_camera(args.calibration)
    views, fk, parent = src.live_arm_views(board, args.device, lambda: open_arm(args), log)
    return HandEyeViews(
        camera,
        [v.record.name for v in views],
        [v.record.detection for v in views],
        [fk(v.extra["q"]) for v in views],
        parent,
    )


def _folder_views(args: argparse.Namespace, board, log) -> HandEyeViews:
    """Images and ViSP-style pose files paired by number; images without a board skipped."""
    from picker.calibration import hand_eye as he
    from picker.calibration import intrinsics as cal
    from picker.camera import load_camera
    from picker.errors import PickerError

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
    views = HandEyeViews(camera, [], [], [], args.parent or "flange")
    for rec, (_, pose_name) in zip(records, pairs, strict=True):
        if rec.detection is None:
            log(f"{rec.name}: skipped, {rec.reason}")
            continue
        views.names.append(rec.name)
        views.detections.append(rec.detection)
        views.T_flange.append(he.load_pose_file(pose_dir / pose_name))
    if not views.detections:  # the board asked for is in none of them: name what to check
        raise PickerError(
            f"{args.images}: no board found in any of its {len(paths)} images: check --size "
            "(inner corners), --pattern and --square"
        )
    return views


def _board_poses(views: HandEyeViews, max_rms: float, log) -> tuple[list, list[float]]:
    """``T_camera_board`` of each view whose pose fits within ``max_rms`` px; the others are
    dropped from ``views`` (logged).

    Raises:
        PickerError: fewer than 3 views fit.
    """
    from picker.calibration import hand_eye as he
    from picker.errors import PickerError

    T_board, rms, keep = [], [], []
    for i, d in enumerate(views.detections):
        if d is None:
            continue
        T, r = he.board_pose(d, views.camera)
        if r > max_rms:
            log(f"{views.names[i]}: skipped, the board pose fits with RMS {r:.2f} px (--size?)")
            continue
        keep.append(i)
        T_board.append(T)
        rms.append(r)
    if len(keep) < 3:  # hand-eye needs 3; too few fits is most often the wrong board
        raise PickerError(
            f"only {len(keep)} of {len(views.detections)} views give a board pose that fits "
            f"(reprojection RMS <= {max_rms:g} px): check --size (inner corners), --square and "
            "--calibration"
        )
    views.names = [views.names[i] for i in keep]
    views.T_flange = [views.T_flange[i] for i in keep]
    return T_board, rms


def _check_sources(args: argparse.Namespace) -> None:
    """Options that only --images uses are refused with --sim/--live, not ignored: there
    the arm's URDF names the parent link and its kinematics give the flange poses."""
    from picker.errors import PickerError

    if args.sim or args.live:
        mode = "--sim" if args.sim else "--live"
        given = [o for o, v in (("--parent", args.parent), ("--poses", args.poses)) if v]
        if given:
            raise PickerError(
                f"{' and '.join(given)} {'are' if len(given) > 1 else 'is'} for --images: with "
                f"{mode} the arm's URDF names the parent link and its kinematics give the poses"
            )


def cmd_hand_eye(args: argparse.Namespace) -> int:
    from picker.calibration import hand_eye as he
    from picker.calibration.mount import CameraMount, save_mount
    from picker.calibration.report import format_hand_eye

    _check_sources(args)
    check_outputs(args)
    board = board_from_args(args, sim=args.sim)
    log = progress_log(args)
    source = _sim_views if args.sim else _live_views if args.live else _folder_views
    views = source(args, board, log)
    T_board, rms = _board_poses(views, args.max_pnp_rms, log)
    result = he.calibrate_hand_eye(
        views.T_flange,
        T_board,
        args.method,
        views.names,
        max_pair_deg=args.max_residual_deg,
        max_pair_mm=args.max_residual_mm,
    )
    result.pnp_rms_px = rms
    out = result.to_json()
    ref = views.reference
    if ref is not None:
        mm, deg = he.compare_poses(result.T_flange_camera, ref)
        out["truth"] = {
            "translation_m": [float(v) for v in ref[:3, 3]],
            "rotation_thetau_rad": [float(v) for v in he.pose_to_vector(ref)[3:]],
            "error_mm": mm,
            "error_deg": deg,
        }
    print(json.dumps(out) if args.json else format_hand_eye(result, ref, views.reference_name))
    if args.out:
        info = {k: out[k] for k in ("method", "residual_deg", "residual_mm", "views")}
        mount = CameraMount(views.parent, result.T_flange_camera, "camera", info)
        bak = save_mount(mount, args.out, comment="picker calibrate hand-eye: camera mount")
        log(f"wrote {args.out}" + (f"; previous kept as {bak}" if bak else ""))
    return 0


def add_hand_eye_parser(cal: argparse._SubParsersAction) -> None:
    """``picker calibrate hand-eye`` and its options."""
    p = cal.add_parser(
        "hand-eye",
        help="eye-in-hand: the camera's mount on the flange (images + flange poses, or --sim)",
        description=(
            "Eye-in-hand calibration: board poses (solvePnP) and flange poses (pose files "
            "like ViSP's rPe*.yaml: tx ty tz tux tuy tuz, or the arm's forward kinematics "
            "with --sim / --live) into cv2.calibrateHandEye. Reports the mount and the "
            "rotation and translation residuals over all pose pairs; --out writes the mount "
            "file the rig loads in place of the URDF's nominal one. Residuals beyond what a "
            "real rig gives (--max-residual-deg/-mm) are refused and nothing is written."
        ),
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--images", help="folder of board images (img1.png ...)")
    src.add_argument("--sim", action="store_true", help="capture with the simulated arm")
    src.add_argument("--live", action="store_true", help="real arm (--port) and --device")
    p.add_argument("--poses", help="folder of flange pose files paired by number (rPe1.yaml)")
    p.add_argument("--calibration", help="camera file (--sim: default the sim's true camera)")
    p.add_argument("--device", help="camera for --live (default: the rig's, else 0)")
    add_board_args(p, "Default chessboard 9x6, ChArUco 7x5 (--sim: 9x7).")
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
    _residual_args(p)
    p.add_argument(
        "--views", type=int_range(1, MAX_VIEWS), default=20, help="--sim: views to collect"
    )
    p.add_argument("--seed", type=seed, default=1, help="--sim: world and lighting seed")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="mount file to write, e.g. calibration/camera_mount.yaml")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_arm_args(p)
    p.set_defaults(func=cmd_hand_eye)


def _residual_args(p: argparse.ArgumentParser) -> None:
    from picker.calibration.hand_eye import MAX_PAIR_MM, MAX_PAIR_ROT_DEG

    p.add_argument(
        "--max-residual-deg",
        type=positive_float,
        default=MAX_PAIR_ROT_DEG,
        help=f"refuse when any pose pair's rotation residual exceeds this [deg] "
        f"(default {MAX_PAIR_ROT_DEG:g})",
    )
    p.add_argument(
        "--max-residual-mm",
        type=positive_float,
        default=MAX_PAIR_MM,
        help=f"refuse when any pose pair's translation residual exceeds this [mm] "
        f"(default {MAX_PAIR_MM:g})",
    )
