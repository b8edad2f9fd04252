"""``picker sim render`` and ``picker bench render``."""

from __future__ import annotations

import argparse
import json

import cv2

from picker.cli import group
from picker.cli._rig_args import add_rig_option, rig_spec
from picker.cli.options import positive_int, seed
from picker.errors import PickerError
from picker.fileio import atomic_write_bytes, atomic_write_text, check_destination


def add_rerun_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rerun", action="store_true", help="spawn the rerun viewer and log to it")
    p.add_argument("--rerun-save", metavar="FILE.rrd", help="record the rerun log to a file")


def open_rerun(args: argparse.Namespace, app: str):
    if not (args.rerun or args.rerun_save):
        return None
    from picker.viz.rerun_log import RerunLog

    return RerunLog(app, spawn=args.rerun, save=args.rerun_save)


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    sim = group(commands, "sim")
    p = sim.add_parser(
        "render",
        help="render the wrist camera's view of a simulated table",
        description=(
            "Draw a world from a scene file and a seed, put the simulated arm in its survey "
            "pose and render what the wrist camera sees (640x480, through the distorted sim "
            "camera model, with randomised lighting and sensor noise)."
        ),
    )
    add_rig_option(p)
    p.add_argument("--scene", help="scene file (default: sim/default.toml)")
    p.add_argument(
        "--seed",
        type=seed,
        default=0,
        help="draws the blocks and the lighting (default: %(default)s)",
    )
    p.add_argument("--arm", help="arm description in hardware/ (default: the scene's)")
    p.add_argument("--out", default="frame.png", help="PNG to write (default: %(default)s)")
    p.add_argument(
        "--overlay",
        action="store_true",
        help="draw the ground truth: boxes, labels, fiducial centres",
    )
    p.add_argument("--truth", metavar="FILE.json", help="also write the ground truth as JSON")
    p.add_argument(
        "--hil",
        action="store_true",
        help="hardware in the loop: the real Dynamixel driver moves emulated servos on a "
        "pseudo-terminal, and the camera renders the pose they report",
    )
    add_rerun_args(p)
    p.set_defaults(func=cmd_render)

    b = bench.add_parser(
        "render",
        help="time to render one frame (JSON: render_ms_median, render_ms_p95)",
        description="Render frames from jittered survey poses and print timing statistics as JSON.",
    )
    b.add_argument(
        "--frames", type=positive_int, default=200, help="frames to time (default: %(default)s)"
    )
    b.add_argument("--seed", type=seed, default=0)
    b.add_argument("--scene", default=None, help="scene file (default: sim/default.toml)")
    b.set_defaults(func=cmd_bench_render)


def cmd_render(args: argparse.Namespace) -> int:
    from picker.camera import sim_camera
    from picker.rigs.hil import HilRig
    from picker.rigs.open import open_rig
    from picker.rigs.sim import SimRig
    from picker.viz.rerun_log import draw_truth, log_rig

    # --truth here is the JSON written, not a truth file: rig_spec sees only the rig flags
    spec = rig_spec(argparse.Namespace(rig=args.rig, hil=args.hil, scene=args.scene, arm=args.arm))
    if spec.backend == "real":
        raise PickerError(f"{spec.path}: a real rig: sim render needs --hil or a sim/hil rig")
    # Every destination checked before the render (and before a HIL emulator starts).
    out = check_destination(args.out, (".png",), what="--out")
    if args.truth:
        check_destination(args.truth, (".json",), what="--truth")
    if args.rerun_save:
        check_destination(args.rerun_save, (".rrd",), what="--rerun-save")
    opened = open_rig(spec, args.seed)  # the files checked first
    assert isinstance(opened, SimRig | HilRig)
    block_side = opened.scene.block_side
    rig = None
    if isinstance(opened, HilRig):
        with opened as hil:
            frame, truth = hil.camera.read_with_truth()
            print(
                f"HIL: driver on {hil.emulator.port}, {len(hil.servo_map.servos)} emulated servos"
            )
    else:
        rig = opened
        frame, truth = rig.camera.read_with_truth()
    image = draw_truth(frame.image, truth) if args.overlay else frame.image
    ok, buf = cv2.imencode(".png", image)
    atomic_write_bytes(out, buf.tobytes())
    if args.truth:
        atomic_write_text(args.truth, json.dumps(truth.to_json(), indent=1))
    rec = open_rerun(args, "picker-sim-render")
    if rec is not None:
        if rig is not None:
            log_rig(rec, rig, frame.image, truth)
        else:  # HIL: the rig is closed; log what the camera saw
            cam = sim_camera()
            rec.log_blocks(truth, block_side)
            rec.log_camera(truth.T_world_camera, cam.K, (cam.width, cam.height), frame.image)
        rec.close()
    in_view = truth.in_view()
    size = f"{image.shape[1]}x{image.shape[0]}"
    print(f"wrote {out} ({size}): {len(in_view)} of {len(truth.blocks)} blocks in view")
    for b in in_view:
        vis = int(b.fiducials_visible.sum())
        box = tuple(round(v, 1) for v in b.box_px or ())
        print(f"  block {b.id} {b.label:7s} box {box}  fiducials visible {vis}/4")
    return 0


def cmd_bench_render(args: argparse.Namespace) -> int:
    from picker.bench.render import bench_render

    print(json.dumps(bench_render(args.frames, args.seed, args.scene)))
    return 0
