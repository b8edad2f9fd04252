"""``picker bringup`` (guided, resumable bring-up into a rig folder) and ``picker bench
bringup``. Thin: the steps are :mod:`picker.bringup`, the benchmark :mod:`picker.bench.bringup`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from picker.cli.options import int_range, seed

STEP_HELP = "port-and-bus, joints, intrinsics, hand-eye or verify"


def cmd_bringup(args: argparse.Namespace) -> int:
    from picker.bringup import STEPS, bring_up, new_setup
    from picker.bringup.runner import check_request, open_state
    from picker.errors import PickerError
    from picker.paths import data_path, default_scene_path, resolve

    check_request(args.resume, args.redo, args.start)
    folder = Path(args.out)
    log = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    state = open_state(folder, args.resume, args.redo, args.start)
    backend = "hil" if args.hil else "real" if args.port else "sim"
    ask = log if args.yes else None  # --yes: instructions printed, not waited on
    if state is None:
        if args.port and not args.camera:
            raise PickerError("--port needs --camera (the wrist camera's device)")
        if args.port == "find":  # the unplug-and-replug difference (picker hw find-port)
            from picker.hardware.find_port import find_port

            args.port = find_port(say=log)
        if backend == "real" and not args.yes:
            input(f"bring-up moves the arm on {args.port}: clear its reach, then press Enter ")
        arm = args.arm or "arm4"
        detector = args.detector or ("blocks" if backend == "real" else "truth")
        if detector != "truth":
            detector = str(resolve(detector, "models"))
        setup = new_setup(
            folder, backend, truth=args.truth, seed=args.seed,
            scene=Path(args.scene) if args.scene else default_scene_path(),
            drawing=data_path("hardware", f"{arm}.toml"), detector=detector,
            port=args.port, camera=args.camera, log=log,
        )  # fmt: skip
        setup.ask = ask
        state, ok = bring_up(setup, pick=not args.no_pick, log=log)
    else:
        was = state.setup.get("backend")
        if (args.sim or args.hil or args.port) and was != backend:
            raise PickerError(
                f"{folder} was brought up on {was}, not {backend}: leave the flag out"
            )
        state, ok = bring_up(
            folder, resume=args.resume, redo=args.redo, start=args.start,
            pick=not args.no_pick, log=log, ask=ask,
        )  # fmt: skip
    rows = [(s, state.steps[s]) for s in STEPS if s in state.steps]
    if args.json:
        print(json.dumps({"ok": ok, "steps": {s: r.__dict__ for s, r in rows}}))
    else:
        print(f"\nbring-up of {folder}:")
        for s, r in rows:
            print(f"  {r.status.upper():4} {s:<13} {r.figure}")
            if not r.passed and r.advice:
                print(f"       advice: {r.advice}")
        if ok:
            print(f"rig file: {folder / 'rig.toml'}  (picker run --rig {folder / 'rig.toml'})")
    return 0 if ok else 1


def cmd_bench_bringup(args: argparse.Namespace) -> int:
    from picker.bench.bringup import bench_bringup

    out = bench_bringup(args.trials, args.seed, hil=args.hil, pick=not args.no_table)
    print(json.dumps(out))
    return 0


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "bringup",
        help="guided bring-up of an arm into a rig folder: bus, joints, lens, mount, first pick",
        description=(
            "Bring up an arm, step by step, into a rig folder (--out rigs/NAME): "
            "port-and-bus (every servo of the map answers at its baud, with its model; a "
            "missing one named with its likely cause), joints (zero offsets and ranges, "
            "hand-guided; on --sim/--hil the script moves each joint to its marks), "
            "intrinsics (the arm moves the camera over a board lying on the table; X, Y, "
            "Size and Skew coverage bars; stops when coverage and RMS are good), hand-eye "
            "(generated poses checked for limits and table clearance; a poor solution is "
            "refused, naming the poses to add), verify (board reprojection on 3 unused "
            "poses, then one block sorted). Each step ends PASS or FAIL with its figure "
            "and one line of advice. The folder holds the state (bringup.json), the log "
            "(bringup.log), the calibrated files and rig.toml, rewritten after every step: "
            "picker run --rig rigs/NAME/rig.toml. On --sim/--hil the simulated hardware is "
            "built to --truth (copied to truth.toml), which the controller never reads. "
            "Exit code 0: every step passed; 1: one failed (its advice printed); 2: bad "
            "input. On the real arm (--port P or --port find, --camera C) you move each joint "
            "to its marks when asked, and lay the 9x6 chessboard of 18 mm squares face up "
            "with its middle 200 mm straight in front of the waist axis, long side "
            "left-right, when asked (once a run); until the lens is calibrated the camera "
            "is aimed with the drawn lens (rig_aiming.toml)."
        ),
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--sim", action="store_true", help="the simulated arm (default)")
    src.add_argument("--hil", action="store_true", help="the real driver on the emulated bus")
    src.add_argument(
        "--port",
        help="the real arm's serial port, e.g. /dev/ttyUSB0; 'find': found by unplugging and "
        "replugging the arm's USB adapter when asked (as picker hw find-port)",
    )
    p.add_argument("--camera", help="the real arm's camera (device index, video or folder)")
    p.add_argument("--out", required=True, metavar="rigs/NAME", help="the rig folder to fill")
    p.add_argument(
        "--truth", metavar="FILE|random",
        help="sim/HIL: build the simulated hardware to this truth file (e.g. "
        "sim/truths/worn_arm.toml), or 'random' to draw one from --seed",
    )  # fmt: skip
    p.add_argument("--seed", type=seed, default=0, help="world seed (and a random truth's)")
    p.add_argument("--arm", help="arm description in hardware/ (default: arm4)")
    p.add_argument("--scene", help="scene of the first pick (default: sim/default.toml)")
    p.add_argument(
        "--detector",
        help="the rig's detector: a model folder in models/, or 'truth' (the simulator's "
        "ground truth; the default on --sim/--hil; the real arm's: blocks)",
    )  # fmt: skip
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="go on from the first step not passed")
    again.add_argument("--redo", metavar="STEP", help=f"run one step again ({STEP_HELP})")
    again.add_argument("--from", dest="start", metavar="STEP", help="run STEP and every later one")
    p.add_argument("--no-pick", action="store_true", help="verify without the first pick")
    p.add_argument(
        "--yes",
        action="store_true",
        help="real arm: do not wait for Enter before it moves or for the board to be laid "
        "(lay it first; the instructions are still printed)",
    )
    p.add_argument("--json", action="store_true", help="the summary as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines (bringup.log has them)")
    p.set_defaults(func=cmd_bringup)
    _register_bench(bench)


def _register_bench(bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "bringup",
        help="bring-up on random truths (JSON: recovered-vs-true errors, blocks placed)",
        description=(
            "N bring-ups on simulated arms built to random truths (--truth random, seeds S.."
            "S+N-1), each scored against its truth: joint_offset_ticks_max, "
            "focal_error_percent_max, mount_error_mm_max, mount_error_deg_max, "
            "bringup_success_rate, bringup_s_median (rig clock); then the default table "
            "sorted with the brought-up rig file and, as the baseline, with the nominal "
            "files on the same arm and table (blocks_placed_rate of each). One JSON object "
            "on stdout; progress on stderr."
        ),
    )
    b.add_argument("--trials", type=int_range(1, 1000), default=3, help="random truths (default 3)")
    b.add_argument("--seed", type=seed, default=0, help="the first truth's seed")
    b.add_argument("--hil", action="store_true", help="on the HIL rig (real time: slow)")
    b.add_argument("--no-table", action="store_true", help="skip the table runs (bring-up only)")
    b.set_defaults(func=cmd_bench_bringup)
