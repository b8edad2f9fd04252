"""``picker servo align``, ``picker servo teach``, ``picker bench align`` and ``bench loop``."""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial

import numpy as np

from picker.cli import group
from picker.cli._rig_args import add_rig_option, rig_spec
from picker.cli.options import float_range, positive_int, seed
from picker.cli.sim import add_rerun_args, open_rerun
from picker.errors import PickerError
from picker.fileio import check_destination
from picker.rigs.spec import RigSpec
from picker.visual_servo.law_registry import LAW_HELP, LAW_NAMES


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    servo = group(commands, "servo")
    _register_align(servo)
    _register_teach(servo)
    _register_benches(bench)


def _register_align(servo: argparse._SubParsersAction) -> None:
    p = servo.add_parser(
        "align",
        help="servo the wrist camera onto a block's fiducials (closed loop, joint-space IBVS)",
        description=(
            "Start in the survey pose, pick the block nearest the image centre and servo the "
            "arm until the RMS feature error stays <= 0.5 px for 5 consecutive frames. Writes "
            "a PNG of the feature trajectories in the image plane and the error over time."
        ),
    )
    _add_sim_or_rig(p)
    p.add_argument(
        "--seed", type=seed, default=0, help="world and lighting seed (default: %(default)s)"
    )
    p.add_argument("--arm", help="arm description in hardware/ (default: the scene's, arm4)")
    p.add_argument("--scene", help="scene file (default: sim/default.toml)")
    p.add_argument(
        "--noise",
        type=float_range(0, 50),
        default=0.0,
        metavar="PX",
        help="extra centroid noise sigma [px]",
    )
    p.add_argument(
        "--perturb",
        action="store_true",
        help="controller models off as in `bench align` (3 %%, 3 mm, 2 deg)",
    )
    _add_miscalibrate(p)
    p.add_argument(
        "--start-jitter",
        type=float_range(0, 1),
        default=0.0,
        metavar="RAD",
        help="random offset of each joint from the survey pose at the start (bench: 0.08)",
    )
    p.add_argument(
        "--law",
        choices=LAW_NAMES,
        default=LAW_NAMES[0],
        help=f"servo-phase law, in joint space ({LAW_HELP}; default: %(default)s)",
    )
    p.add_argument("--desired", metavar="FILE.json", help="a taught s* (from `picker servo teach`)")
    p.add_argument("--out", default="align.png", help="figure to write (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_rerun_args(p)
    p.set_defaults(func=cmd_align)


def _register_teach(servo: argparse._SubParsersAction) -> None:
    t = servo.add_parser(
        "teach",
        help="record s* from the current image (teach by showing)",
        description=(
            "Record the fiducial square the camera sees now as the desired features s*. In "
            "simulation (--sim) the arm is first moved to the planned desired pose above "
            "the block nearest the image centre."
        ),
    )
    _add_sim_or_rig(t)
    t.add_argument("--seed", type=seed, default=0)
    t.add_argument("--arm", help="arm description in hardware/")
    t.add_argument("--out", default="s_star.json", help="file to write (previous kept as .bak)")
    t.set_defaults(func=cmd_teach)


def _register_benches(bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "align",
        help="alignment accuracy over random trials (JSON: success_rate, final_rms_px_*)",
        description=(
            "Random block placements and start poses, 0.3 px noise, perturbed models. JSON: "
            "success_rate, final_rms_px_median/p95, converge_s_median and phase_s_median "
            "(coarse: servoing on the first plan of s*, servo: on the replanned s*, fine: "
            "tick steps at rest)."
        ),
    )
    b.add_argument("--trials", type=positive_int, default=200)
    b.add_argument("--seed", type=seed, default=0)
    b.add_argument("--arm", help="arm description in hardware/ (default: arm4)")
    b.add_argument(
        "--law",
        choices=LAW_NAMES,
        default=LAW_NAMES[0],
        help="servo-phase law (default: %(default)s)",
    )
    _add_miscalibrate(b)
    b.set_defaults(func=cmd_bench_align)

    lb = bench.add_parser(
        "loop",
        help="per-cycle compute time of the alignment loop (JSON: cycle_ms_median, cycle_ms_p99)",
    )
    lb.add_argument(
        "--trials",
        type=positive_int,
        default=3,
        help="alignment runs to time (default: %(default)s)",
    )
    lb.add_argument("--seed", type=seed, default=0)
    lb.add_argument("--arm", help="arm description in hardware/")
    lb.set_defaults(func=cmd_bench_loop)


def _add_miscalibrate(p: argparse.ArgumentParser) -> None:
    from picker.bench.miscalibration import MISCALIBRATE_HELP

    p.add_argument(
        "--miscalibrate",
        type=float_range(0, 1, hi_open=True),
        metavar="F",
        help=MISCALIBRATE_HELP,
    )


def _add_sim_or_rig(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sim",
        action="store_true",
        help="simulated arm and camera (required without a sim --rig; the real arm aligns "
        "in `picker run`)",
    )
    add_rig_option(p)


def _sim_spec(args: argparse.Namespace, what: str) -> RigSpec:
    """The simulated rig to run on: ``--rig``'s file (a sim rig, or any with ``--sim``:
    its files on the simulator) with ``--arm``/``--scene`` on top, else ``--sim``'s.

    Raises:
        PickerError: neither ``--sim`` nor a sim rig file.
        ConfigError: the rig file is bad (naming it and the key).
    """
    if not args.sim and not args.rig:
        raise PickerError(
            f"{what} runs on the simulated arm and camera only: use --sim or --rig FILE (on "
            "the real arm the alignment runs inside `picker run --port PORT`)"
        )
    spec = rig_spec(args)
    if spec.backend != "sim":
        raise PickerError(
            f"{what} runs on the simulated arm only: {args.rig} is a {spec.backend} rig "
            "(add --sim to run its files on the simulator)"
        )
    return spec


def cmd_align(args: argparse.Namespace) -> int:
    spec = _sim_spec(args, "picker servo align")
    from picker.bench.miscalibration import Miscalibration, miscalibration_rng
    from picker.bench.trials import BENCH_PERTURBATION, Perturbation, align_config, run_trial
    from picker.visual_servo.teach import load_taught
    from picker.viz.align_plot import save_alignment_png
    from picker.viz.rerun_log import log_alignment, log_sim_frame

    # Checked before the run: a bad --out used to fail only after the whole alignment.
    check_destination(args.out, (".png",), what="--out")
    if args.rerun_save:
        check_destination(args.rerun_save, (".rrd",), what="--rerun-save")
    if args.perturb and args.miscalibrate is not None:
        raise PickerError("--perturb and --miscalibrate are two ways to be off: give one")
    if args.rig and args.miscalibrate is not None:
        raise PickerError(
            "--miscalibrate builds its own hardware truth; a rig file has its own (sim.truth): "
            "give one"
        )
    desired = load_taught(args.desired) if args.desired else None
    mis = None if args.miscalibrate is None else Miscalibration(args.miscalibrate)
    truth = None if mis is None else partial(mis.truth, rng=miscalibration_rng(args.seed))
    rec = open_rerun(args, "picker-servo-align")

    def log(frame, rig) -> None:
        if rec is not None:
            log_sim_frame(rec, frame, rig)

    from picker.rigs.open import open_sim_rig

    sim_rig = open_sim_rig(spec, args.seed) if args.rig else None
    scene = sim_rig.scene if sim_rig is not None else args.scene
    try:
        tr = run_trial(
            args.seed,
            arm=args.arm,
            scene=scene,
            config=align_config(scene, law=args.law),
            noise_px=args.noise,
            perturbation=BENCH_PERTURBATION if args.perturb else Perturbation(),
            on_frame=log,
            desired_px=desired,
            start_jitter=args.start_jitter,
            truth=truth,
            rig=sim_rig,
        )
    except BaseException:
        if sim_rig is not None:  # run_trial closes only the rigs it built
            sim_rig.close()
        raise
    tr.rig.close()
    r = tr.result
    if rec is not None:
        log_alignment(rec, r)
        rec.close()
    out = save_alignment_png(r, args.out)
    summary = {
        "converged": r.converged,
        "outcome": r.outcome.value,
        "reason": r.reason,
        "block": tr.block_label,
        "steps": len(r.steps),
        "duration_s": round(r.duration_s, 3),
        "final_error_px": round(r.final_error_px, 4),
        "true_final_rms_px": round(tr.true_final_rms_px, 4),
        "true_final_rms_modelled_px": round(tr.true_final_rms_modelled_px, 4),
        "figure": str(out),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        state = "aligned" if r.converged else "NOT aligned"
        when = f"after {r.duration_s:.2f} s ({len(r.steps)} frames)"
        print(f"{state} on the {tr.block_label} block {when}: {r.reason}")
        err = f"{r.final_error_px:.3f} px measured, {tr.true_final_rms_px:.3f} px true"
        if tr.true_final_rms_modelled_px != tr.true_final_rms_px:
            err += f" ({tr.true_final_rms_modelled_px:.3f} px against the models' s*)"
        print(f"final RMS error {err}; figure {out}")
    return 0 if r.converged else 1


def cmd_teach(args: argparse.Namespace) -> int:
    spec = _sim_spec(args, "picker servo teach")
    from picker.bench.trials import scene_square_side
    from picker.rigs.open import open_sim_rig
    from picker.visual_servo.teach import save_taught, teach_at_planned_pose

    check_destination(args.out, (".json",), what="--out")
    with open_sim_rig(spec, args.seed) as rig:
        pixels, q = teach_at_planned_pose(rig, scene_square_side(rig.scene))
    save_taught(args.out, pixels, arm=rig.servo_map.name, seed=args.seed, q=q.round(6).tolist())
    print(f"taught s* {np.round(pixels, 2).tolist()} -> {args.out}", file=sys.stdout)
    return 0


def cmd_bench_align(args: argparse.Namespace) -> int:
    from picker.bench.align import bench_align

    result = bench_align(
        args.trials, args.seed, args.arm, law=args.law, miscalibrate=args.miscalibrate
    )
    print(json.dumps(result))
    return 0


def cmd_bench_loop(args: argparse.Namespace) -> int:
    from picker.bench.align import bench_loop

    print(json.dumps(bench_loop(args.trials, args.seed, args.arm)))
    return 0
