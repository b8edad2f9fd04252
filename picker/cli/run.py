"""``picker run``: sort blocks into bins (sim, HIL or the real arm), and ``--graph``."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from picker.cli._rig_args import DEFAULT_SERVO_MAP, add_backend_options, rig_spec
from picker.cli.options import add_task_bench_options, positive_int, seed
from picker.errors import ConfigError, PickerError
from picker.fileio import check_destination, check_folder
from picker.visual_servo.law_registry import LAW_NAMES

if TYPE_CHECKING:
    from picker.rigs.checks import CheckedRig
    from picker.task.interrupts import SigtermGuard
    from picker.task.resume import RunContext

#: Where ``picker run`` keeps its report unless ``--report`` says otherwise.
DEFAULT_REPORT = "out/run_report.json"


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "run",
        help="pick and place: find the requested blocks, align, grasp, sort into bins",
        description=(
            "Survey the table, detect the blocks (Faster R-CNN), plan the pick order of least "
            "travel, then for each block: approach, align on its fiducials (IBVS), grasp and "
            "verify, carry it to the bin of its class and release. --sim runs in-process on "
            "the simulated arm (faster than real time), --hil drives the real Dynamixel "
            "driver against the emulated servo bus, --port/--camera the real arm. Blocks "
            "outside --only or beyond --count are reported not_requested (not failures, not "
            "in the rate). Exit code 0: the request met (every requested block placed; with "
            "--count N, N placed); 1: not (the report says why); 2: bad input; 3: FAULT (the "
            "arm was stopped); 130: Ctrl-C, 143: SIGTERM (the arm stopped as on a FAULT, the "
            "report and recording written)."
        ),
    )
    add_backend_options(p)
    p.add_argument(
        "--servo-map", help=f"the arm's servo map (real arm default: {DEFAULT_SERVO_MAP})"
    )
    p.add_argument(
        "--intrinsics",
        help="the camera's calibration file (picker calibrate camera): required on the real "
        "arm; on --sim/--hil what the controller believes (default: the nominal lens)",
    )
    p.add_argument(
        "--mount",
        help="camera mount file from picker calibrate hand-eye (on --sim/--hil what the "
        "controller believes; default: the URDF's)",
    )
    p.add_argument("--scene", help="scene file: blocks and bins (default: sim/default.toml)")
    p.add_argument("--seed", type=seed, default=0, help="simulated world seed (default: 0)")
    p.add_argument("--arm", help="arm description in hardware/ (sim/HIL; default: the scene's)")
    p.add_argument(
        "--truth",
        metavar="FILE|random",
        help="sim/HIL: build the simulated hardware to this truth file (servo horn offsets and "
        "hard stops, lens, camera mount; e.g. sim/truths/worn_arm.toml), or 'random' to draw "
        "one from --seed; the controller still sees only the nominal files",
    )
    p.add_argument("--sort", metavar="CLASS=BIN,...", help="where each class goes")
    p.add_argument("--only", metavar="CLASS", help="pick only blocks of this class")
    p.add_argument(
        "--count",
        type=positive_int,
        help="stop after this many blocks placed (with --resume, those placed before count)",
    )
    p.add_argument(
        "--detector",
        help="model folder in models/ (default: blocks); 'truth' reads the simulator's "
        "ground truth instead, to tell detector errors from the rest",
    )
    p.add_argument(
        "--law",
        choices=LAW_NAMES,
        help="the alignment's servo-phase law (see `picker servo align --help`; "
        f"default: {LAW_NAMES[0]}, on a moving table (the scene's [motion]) kalman)",
    )
    p.add_argument("--figures", metavar="DIR", help="write one PNG per alignment here")
    p.add_argument("--rerun-save", metavar="FILE.rrd", help="record the run for the rerun viewer")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    _add_output_options(p)
    p.set_defaults(func=cmd_run)
    _register_bench(bench)


def _add_output_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--report",
        metavar="FILE.json",
        default=DEFAULT_REPORT,
        help="keep the run's report here, rewritten atomically after every block and at "
        "the end, so that --resume can continue however the run ended (default: "
        "%(default)s, under the working folder)",
    )
    p.add_argument(
        "--resume",
        metavar="REPORT.json",
        help="continue the run that wrote this report (same backend, scene, --seed and "
        "--arm): its placed blocks are kept (and looked for in their bins), the rest of "
        "the table surveyed again. On --sim and --hil the simulated world is put back as "
        "the report left it (it lived in the earlier process); on the real arm the table "
        "is as it is. The new report includes the earlier placed blocks.",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr (only the report)")
    p.add_argument(
        "--log-json",
        action="store_true",
        help="progress as JSON lines on stderr, one per transition (t: seconds since the "
        "run began, simulated on --sim), instead of the readable lines",
    )
    p.add_argument(
        "--graph", metavar="FILE", help="write the state diagram (.dot or .mmd) and exit"
    )


def _register_bench(bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "pick",
        help="whole sorting tasks on random tables (JSON: blocks_placed_rate, block_s_median)",
        description=(
            "Random tables of 3 classes x 2 blocks, perturbed calibration and 0.3 px centroid "
            "noise as in `bench align`, the shipped detector; scored on the simulator's truth. "
            "Times per placed block: block_s_median, phase_s_median (each state, and the "
            "survey's share), cycle_bound_s_median (the same moves at the servos' limits, "
            "alignment taking no time) and block_s_over_bound_median."
        ),
    )
    add_task_bench_options(b, "trials", 30)
    b.add_argument(
        "--scene", metavar="FILE", help="that scene's tables as drawn (e.g. sim/crowded.toml)"
    )
    b.add_argument(
        "--moving",
        metavar="SPEED",
        type=float,
        help="the table moves at SPEED m/s (the scene's [motion]; without --scene the "
        "default tables on sim/turntable.toml, SPEED at its rim; 0: still)",
    )
    b.set_defaults(func=cmd_bench_pick)


def cmd_bench_pick(args: argparse.Namespace) -> int:
    from picker.bench.pick import bench_pick

    scene = None if args.scene is None else Path(args.scene)
    r = bench_pick(
        args.trials, args.seed, args.arm, args.hil, args.detector, scene=scene,
        moving=args.moving,
    )  # fmt: skip
    print(json.dumps(r))
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    if args.graph:
        check_destination(args.graph, (".dot", ".mmd"), what="--graph")
        from picker.fileio import atomic_write_text
        from picker.task.states import graph

        fmt = "dot" if args.graph.endswith(".dot") else "mermaid"
        atomic_write_text(args.graph, graph(fmt))
        print(f"wrote the state diagram ({fmt}) to {args.graph}")
        return 0
    from picker.task.interrupts import sigterm_raises

    with sigterm_raises() as guard:  # SIGTERM stops the arm as Ctrl-C does (exit 143)
        return _run(args, guard)


def _run(args: argparse.Namespace, guard: SigtermGuard) -> int:
    # Everything is checked before the rig opens (on the real arm: before the port opens
    # and torque comes on): destinations, the request, the files, the detector.
    _check_options(args)
    from picker.rigs.checks import check_rig
    from picker.task import launch
    from picker.task.config import Table, TaskConfig

    # a law asked for is the law on a still and on a moving table
    cfg = TaskConfig() if args.law is None else TaskConfig(align_law=args.law, moving_law=None)
    rig_files = check_rig(rig_spec(args), args.seed)  # every file the rig needs, checked
    table = Table.from_scene(rig_files.scene)
    request = launch.make_request(table, args.sort, args.only, args.count)
    _say_truth(args, rig_files)
    context = _context(rig_files)
    if args.resume:
        launch.check_resume(args.resume, context)
    detector = _detector(rig_files, request)
    configure_logging(args.quiet, args.log_json)
    listener = None
    if args.rerun_save:
        from picker.viz.task_log import TaskRecorder

        listener = TaskRecorder(args.rerun_save)
    figures = Path(args.figures) if args.figures else None
    try:
        # run_task holds the rig in a `with` from here on: on_stop on every way out
        from picker.rigs.open import open_rig

        rig = open_rig(rig_files)
        if args.resume:
            res = launch.resume_task(
                rig, table, request, args.resume, detector, listener=listener,
                figures=figures, context=context, save_to=args.report, cfg=cfg,
            )  # fmt: skip
        else:
            res = launch.run_task(
                rig, table, request, detector, listener=listener, figures=figures,
                context=context, report_path=args.report, cfg=cfg,
            )  # fmt: skip
    finally:
        guard.disarm()  # the arm is stopped: the report and recording are written whatever
        recording = listener.close() if listener is not None else None
    if args.json:
        print(json.dumps(res.report.to_json()))
    else:
        print(res.report.table())
    out = sys.stderr if args.json else sys.stdout
    _say_written(res.report.figures, figures, recording, out)
    print(f"wrote the report {args.report} (--resume {args.report} continues the run)", file=out)
    return res.exit_code


def configure_logging(quiet: bool, json_lines: bool) -> None:
    """Progress on stderr (readable, or JSON lines), or with ``quiet`` nothing at all: not
    even the driver's retry warnings, which Python would otherwise print by itself."""
    if quiet:
        logging.getLogger("picker").addHandler(logging.NullHandler())
        logging.getLogger("picker").propagate = False
        return
    from picker.task.progress import show_progress

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    show_progress(json_lines=json_lines)


def _say_written(figures: list[str], folder: Path | None, recording: Path | None, out) -> None:
    """Where the run's figures and recording went (stdout; stderr beside ``--json``)."""
    if folder is not None:
        print(f"wrote {len(figures)} alignment figure(s) to {folder}/", file=out)
    if recording is not None:
        print(f"wrote the recording {recording} (open it with: rerun {recording})", file=out)


def _context(rig: CheckedRig) -> RunContext:
    from picker.task.resume import RunContext

    spec = rig.spec
    if spec.backend == "real":
        return RunContext.of("real", rig.scene.path, None, str(spec.servo_map))
    return RunContext.of(spec.backend, rig.scene.path, rig.seed, rig.servo_map.name, rig.truth)


def _check_options(args: argparse.Namespace) -> None:
    """The options that need no file read: destinations, and which backend goes with what."""
    check_destination(args.report, (".json",), what="--report")
    if args.rerun_save:
        check_destination(args.rerun_save, (".rrd",), what="--rerun-save")
    if args.figures:
        check_folder(args.figures, what="--figures")
    if args.port and not args.intrinsics and not args.rig:
        raise PickerError("--port needs --intrinsics FILE (the camera's calibration)")
    if args.port and args.detector == "truth":
        raise PickerError("--detector truth needs a simulated camera (--sim or --hil)")
    if args.port and args.truth:
        raise PickerError("--truth builds simulated hardware: it needs --sim or --hil")


def _detector(rig: CheckedRig, request):
    """The detector the rig names (or ``truth``), checked against the requested classes;
    from a rig file, the error names its ``task.detector``."""
    from picker.task import launch

    spec = rig.spec
    name = spec.detector or "blocks"
    if name == "truth":  # the simulator names every class
        return name
    detector = launch.load_detector(name)
    try:
        launch.check_detector_classes(detector, request, name)
    except PickerError as e:
        if spec.path is None or "detector" in spec.from_flags:
            raise
        raise ConfigError(
            spec.path, f"{e} (the bins of {rig.scene.path})", "task.detector"
        ) from None
    return detector


def _say_truth(args: argparse.Namespace, rig: CheckedRig) -> None:
    """Which truth the simulated hardware is built to (stderr; not with --quiet/--log-json)."""
    if rig.truth is not None and not (args.quiet or args.log_json):
        print(f"simulated hardware built to {rig.truth.path} (the controller sees the nominal "
              "files)", file=sys.stderr)  # fmt: skip
