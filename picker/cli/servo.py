"""``picker servo sim``: run a visual-servoing scenario on the free-flying camera simulator.

Thin: parse, call :mod:`picker.visual_servo.simulator`, print. Other modules add ``servo align``
and ``servo teach`` to the same ``picker servo`` group.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from picker.cli import group
from picker.paths import resolve


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    servo = group(commands, "servo")
    p = servo.add_parser(
        "sim",
        help="run an IBVS scenario on a free-flying camera (no arm)",
        description=(
            "Run the scenario's IBVS law on a simulated 6-DOF camera that follows the "
            "commanded twist exactly (like ViSP's vpSimulatorCamera). Scenario files are "
            "documented in docs/servo_scenarios.md; shipped ones are in sim/scenarios/. "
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
    p.set_defaults(func=cmd_sim)


def cmd_sim(args: argparse.Namespace) -> int:
    from picker.visual_servo.scenario import load_scenario
    from picker.visual_servo.simulator import ServoSimulation

    scenario = load_scenario(resolve(args.scenario, "sim"))
    sim = ServoSimulation(scenario)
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
