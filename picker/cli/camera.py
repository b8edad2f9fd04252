"""``picker camera list | check``: the real camera (USB device, video file, image folder).

Thin: the camera is :class:`picker.hardware.opencv_camera.OpenCVCamera`.
"""

from __future__ import annotations

import argparse
import json

from picker.cli import group
from picker.cli._calibration_args import check_not_an_input
from picker.cli.options import int_range, positive_float, positive_int
from picker.fileio import check_destination

#: V4L2 numbers devices below 64; each index tried costs an open attempt (up to seconds).
MAX_INDEX = 64


def cmd_list(args: argparse.Namespace) -> int:
    from picker.hardware.camera_probe import list_devices

    devices = list_devices(args.max_index)
    if args.json:
        print(json.dumps(devices))
        return 0
    if not devices:
        print(f"no camera device opens (tried indices 0..{args.max_index - 1})")
        return 0
    for d in devices:
        modes = ", ".join(f"{w}x{h}@{fps:g}" for w, h, fps in d["modes"]) or "(no probed mode)"
        print(f"device {d['index']} ({d['backend']}): {modes}")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from picker.camera import load_camera
    from picker.hardware.camera_probe import check_camera
    from picker.hardware.opencv_camera import OpenCVCamera

    # checked before the camera opens: not a PNG name, or over a recorded input frame
    check_destination(args.snapshot, (".png",), what="--snapshot")
    check_not_an_input(args.snapshot, "--snapshot", {"--device": args.device})
    model = load_camera(args.calibration) if args.calibration else None
    with OpenCVCamera(
        args.device,
        model=model,
        width=args.width,
        height=args.height,
        fps=args.fps,
        timeout_s=args.timeout,
    ) as cam:
        print(cam.describe())
        out = check_camera(cam, args.seconds, args.snapshot)
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"{out['frames']} frames in {out['seconds']:.2f} s: {out['fps']:.1f} fps; "
        f"dropped {out['dropped']}, superseded (not read in time) {out['superseded']}; "
        f"latency mean {out['latency_ms_mean']:.1f} ms, max {out['latency_ms_max']:.1f} ms"
    )
    if out["snapshot"]:
        print(f"snapshot: {out['snapshot']}")
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    cam = group(commands, "camera")
    p = cam.add_parser("list", help="camera devices that open, with the modes they accept")
    p.add_argument(
        "--max-index",
        type=int_range(1, MAX_INDEX),
        default=8,
        help=f"try indices below this (default 8, at most {MAX_INDEX})",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_list)
    p = cam.add_parser(
        "check",
        help="read a camera for a while: fps achieved, drops, latency; a snapshot PNG",
        description=(
            "Open a camera (device index, video file or folder of images), set and read back "
            "the mode, lock auto-exposure and autofocus where the driver allows, then read "
            "frames for --seconds and report the fps achieved, dropped frames and latency "
            "(read time minus capture time)."
        ),
    )
    p.add_argument("--device", default="0", help="index, video file or image folder (0)")
    p.add_argument("--seconds", type=positive_float, default=5.0, help="how long to read (5)")
    p.add_argument("--width", type=positive_int, help="requested width [px]")
    p.add_argument("--height", type=positive_int, help="requested height [px]")
    p.add_argument("--fps", type=positive_float, help="requested frame rate")
    p.add_argument(
        "--timeout", type=positive_float, default=2.0, help="no frame for this long: error"
    )
    p.add_argument("--calibration", help="camera file whose size the frames must match")
    p.add_argument("--snapshot", default="camera_check.png", help="PNG of the last frame")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_check)
