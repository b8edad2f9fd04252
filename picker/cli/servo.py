"""``picker servo sim``: run a visual-servoing scenario on the free-flying camera simulator,
and ``picker bench track``: how closely a law follows a moving target there.

Thin: parse, call :mod:`picker.visual_servo.simulator` / :mod:`picker.bench.track`, print.
Other modules add ``servo align`` and ``servo teach`` to the same ``picker servo`` group.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from picker.cli import group
from picker.cli.options import float_range, positive_int, seed
from picker.paths import resolve
from picker.visual_servo.law_registry import LAW_HELP, LAW_NAMES


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    servo = group(commands, "servo")
    p = servo.add_parser(
        "sim",
        help="run a visual-servoing scenario on a free-flying camera (no arm)",
        description=(
            "Run the scenario's law ([law] name, IBVS by default) on a simulated 6-DOF camera "
            "that follows the commanded twist exactly (like ViSP's vpSimulatorCamera). "
            "Scenario files are documented in docs/servo_scenarios.md; shipped ones are in "
            "sim/scenarios/. "
            "Exit status 0 when the error reached the scenario's stop threshold, 1 otherwise."
        ),
    )
    p.add_argument(
        "--scenario",
        required=True,
        metavar="FILE.toml",
        help="scenario file (a path, or a name under sim/, e.g. scenarios/square.toml)",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object per step (step, t, v, error_norm), then the summary",
    )
    p.add_argument(
        "--law", choices=LAW_NAMES, help=f"run this law instead of the scenario's ({LAW_HELP})"
    )
    p.set_defaults(func=cmd_sim)
    _register_bench_track(bench)


def _register_bench_track(bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "track",
        help="tracking a moving target in the free-flying sim (JSON: tracking_rms_px, lag_px, "
        "success_rate)",
        description=(
            "Run a law on a moving-target scenario (default seed 002's railway, "
            "sim/scenarios/railway.toml) from jittered starts (1 cm, 2 deg), beside the "
            "proportional law (ibvs) on the same starts: tracking_rms_px (RMS over the run), "
            "lag_px (steady state: mean over the last third), success_rate (target kept and "
            "lag_px <= --tol-px), lag_ratio (the law's lag over the baseline's)."
        ),
    )
    b.add_argument("--law", choices=LAW_NAMES, default="kalman", help="%(default)s by default")
    b.add_argument(
        "--speed", type=float_range(0, 5), metavar="V", help="target speed [m/s] (its path kept)"
    )
    b.add_argument(
        "--ki", type=float_range(0, 1e3), metavar="MU", help="the pi law's integral gain [1/s^2]"
    )
    b.add_argument("--trials", type=positive_int, default=5)
    b.add_argument("--seed", type=seed, default=0)
    b.add_argument("--scenario", metavar="FILE.toml", help="default: scenarios/railway.toml")
    b.add_argument("--tol-px", type=float_range(0, 1e3), default=1.0, metavar="PX")
    b.add_argument(
        "--noise",
        type=float_range(0, 50),
        default=0.3,
        metavar="PX",
        help="pixel noise sigma the laws see (default: %(default)s)",
    )
    from picker.cli.bench_track import add_block_options

    add_block_options(b)  # --target block: the arm on a moving table
    b.set_defaults(func=cmd_bench_track)


def cmd_bench_track(args: argparse.Namespace) -> int:
    from picker.bench.track import bench_track
    from picker.cli.bench_track import block_target, cmd_bench_track_block

    if block_target(args):
        return cmd_bench_track_block(args)
    scenario = resolve(args.scenario, "sim") if args.scenario else None
    result = bench_track(
        args.law, speed=args.speed, ki=args.ki, trials=args.trials, seed=args.seed,
        scenario=scenario, tol_px=args.tol_px, noise_px=args.noise,
    )  # fmt: skip
    print(json.dumps(result))
    return 0


def cmd_sim(args: argparse.Namespace) -> int:
    from picker.visual_servo.scenario import load_scenario
    from picker.visual_servo.simulator import ServoSimulation

    scenario = load_scenario(resolve(args.scenario, "sim"))
    sim = ServoSimulation(scenario, args.law)
    out = sys.stdout
    first = None
    for step in sim.steps():
        if first is None:
            first = step
        if args.json:
            out.write(json.dumps(step.to_json()) + "\n")
    summary = sim.summary
    assert summary is not None
    if args.json:
        out.write(json.dumps(summary.to_json()) + "\n")
    else:
        start = first.error_norm if first is not None else summary.error_norm
        state = "converged" if summary.converged else f"did not converge ({summary.reason})"
        if scenario.target.moving and summary.reason == "max_steps":
            within = "within" if summary.converged else "not within"
            state = f"tracked the moving target, {within} the stop threshold at the end,"
        print(f"{scenario.path.name}: {state} after {summary.steps} steps ({summary.t:g} s)")
        print(
            f"  error norm {start:.4g} -> {summary.error_norm:.4g} "
            f"(stop at {scenario.stop_error_norm:g})"
        )
        if summary.translation_error is not None:
            print(
                f"  to the desired pose: {summary.translation_error * 1e3:.3g} mm, "
                f"{math.degrees(summary.rotation_error or 0.0):.3g} deg"
            )
        if summary.left_image:
            print("  note: points left the image on the way")
    return 0 if summary.converged else 1
