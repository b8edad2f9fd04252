"""``picker bench pick``: whole sorting tasks on randomised tables, scored on the truth.

Each trial: a table with 3 of the scene's classes, 2 blocks each, drawn from seed
``seed + i``; the controller's camera intrinsics and mount perturbed and 0.3 px centroid
noise, as in ``bench align``; the shipped detector. A block counts as placed when the
simulator finds it in the bin of its *true* class (a mislabelled block put in the wrong bin
is a failure). Feasible blocks are those the task did not report infeasible.
"""

from __future__ import annotations

import sys
import time
import traceback
from dataclasses import asdict, replace

import numpy as np

from picker.bench.align import BENCH_NOISE_PX
from picker.bench.trials import BENCH_PERTURBATION, perturbed_models, pixel_noise
from picker.paths import data_path
from picker.sim.scene import load_scene
from picker.task.config import Table
from picker.task.launch import load_detector, make_request
from picker.task.machine import PickAndPlace


def _rig(scene, seed: int, arm: str | None, hil: bool):
    if hil:
        from picker.rigs.hil import make_hil_rig

        return make_hil_rig(scene, seed, arm=arm)
    from picker.rigs.sim import make_rig

    return make_rig(scene, seed, arm=arm)


def run_pick_trial(seed: int, arm: str | None, hil: bool, detector, detector_spec: str) -> dict:
    """One sorting task; returns its scores (see the module docstring)."""
    base = load_scene(data_path("sim", "default.toml"))
    rng = np.random.default_rng(seed + 7_000_001)
    classes = tuple(str(c) for c in rng.choice(base.classes, 3, replace=False))
    scene = replace(base, block_count=(6, 6), classes=classes)
    t_wall = time.perf_counter()
    rig = _rig(scene, seed, arm, hil)
    with rig:
        true_model = getattr(rig, "true_model", rig.model)
        rig.model, rig.camera_model = perturbed_models(
            true_model, rig.camera.model, BENCH_PERTURBATION, rng
        )
        table = Table.from_scene(scene)
        det = detector if detector is not None else load_detector(detector_spec, rig)
        task = PickAndPlace(
            rig, det, table, make_request(table, None, None, None),
            measure=pixel_noise(BENCH_NOISE_PX, rng),
        )  # fmt: skip
        report = task.run()
        truth_bins = {b.label: b.name for b in scene.bins}
        infeasible = [b for b in report.blocks if b.outcome == "infeasible"]
        placed = sum(b.in_bin == truth_bins[b.label] for b in rig.world.blocks)
        n = len(rig.world.blocks)
    feasible = n - len(infeasible)
    fails = [
        {"seed": seed, "block": b.name, "state": b.failed_in, "reason": b.reason}
        for b in report.blocks
        if b.outcome == "failed"
    ]
    if report.state == "FAULT":
        fails.append({"seed": seed, "block": None, "state": "FAULT", "reason": report.reason})
    per_block = [sum(b.phase_s.values()) for b in report.blocks if b.outcome == "placed"]
    survey = report.sim_s - sum(sum(b.phase_s.values()) for b in report.blocks)
    return {
        "placed": placed,
        "feasible": feasible,
        "infeasible": len(infeasible),
        "completed": report.state == "DONE" and placed == feasible,
        "block_s": [t + survey / max(len(per_block), 1) for t in per_block],
        "failures": fails,
        "wall_s": time.perf_counter() - t_wall,
    }


def bench_pick(
    trials: int = 30,
    seed: int = 0,
    arm: str | None = None,
    hil: bool = False,
    detector: str = "blocks",
    progress: bool = True,
) -> dict:
    """Sorting tasks on randomised tables (see the module docstring); one JSON-ready dict."""
    det = None if detector == "truth" else load_detector(detector, None)  # type: ignore[arg-type]
    placed = feasible = infeasible = completed = 0
    block_s: list[float] = []
    failures: list[dict] = []
    walls: list[float] = []
    unhandled = 0
    for i in range(trials):
        try:
            r = run_pick_trial(seed + i, arm, hil, det, detector)
        except Exception as e:  # the target is none: count it, keep going
            unhandled += 1
            failures.append(
                {"seed": seed + i, "block": None, "state": "unhandled",
                 "reason": "".join(traceback.format_exception_only(e)).strip()}
            )  # fmt: skip
            continue
        placed += r["placed"]
        feasible += r["feasible"]
        infeasible += r["infeasible"]
        completed += r["completed"]
        block_s += r["block_s"]
        failures += r["failures"]
        walls.append(r["wall_s"])
        if progress:
            print(
                f"\rbench pick: task {i + 1}/{trials}, placed {placed}/{feasible}",
                end="", file=sys.stderr,
            )  # fmt: skip
    if progress:
        print(file=sys.stderr)
    return {
        "arm": arm or "arm4",
        "hil": hil,
        "trials": trials,
        "blocks_placed_rate": round(placed / feasible, 4) if feasible else None,
        "tasks_completed_rate": round(completed / trials, 4) if trials else None,
        "block_s_median": round(float(np.median(block_s)), 3) if block_s else None,
        "infeasible": infeasible,
        "placed": placed,
        "feasible": feasible,
        "unhandled_exceptions": unhandled,
        "failures": failures,
        "wall_s_per_task": round(float(np.mean(walls)), 2) if walls else None,
        "detector": detector,
        "pixel_noise_px": BENCH_NOISE_PX,
        "perturbation": {k: round(v, 5) for k, v in asdict(BENCH_PERTURBATION).items()},
    }
