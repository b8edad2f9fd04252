"""``picker bench pick``: whole sorting tasks on randomised tables, scored on the truth.

Each trial draws a table from seed ``seed + i``: by default one with 3 of the default
scene's classes, 2 blocks each; with ``scene`` that scene's own tables (``sim/crowded.toml``:
12-20 blocks); with ``moving`` (``--moving SPEED``) on a table moving at that speed (the
scene's ``[motion]``; without ``scene``, the default tables on ``sim/turntable.toml``). The
controller's camera intrinsics and mount are perturbed and 0.3 px
centroid noise added, as in ``bench align``; the rig is built with those beliefs. A block
counts as placed when the simulator finds it in the bin of its *true* class resting on the
bin's floor (a mislabelled block in the wrong bin, or one set down on another block, is a
failure; ``stacked`` counts the latter). Feasible blocks are those the task did not report
infeasible or bound for a bin that the truth says is full (``bin_full``; one turned away
from a bin that misnamed blocks filled is a failure). A block the task never saw is judged
on its true pose by the check the task applies to what it sees (``check_block`` through the
controller's model): infeasible there, it counts as ``infeasible`` (``unseen_infeasible``
says how many); feasible, it is a failure ("never seen"). ``failures`` lists the blocks the
task reported failed, those the simulator finds in another class's bin (the task thinks
them placed), and the feasible blocks it never saw.

Time per placed block: ``block_s_median`` (its states' time plus an equal share of the
time no block's state took: home, survey, detection), ``phase_s_median`` (each state's
median over the placed blocks, ``survey`` the share), and ``cycle_bound_s_median``, the
same moves at the servos' limits with the alignment taking no time
(:mod:`picker.bench.cycle`), with ``block_s_over_bound_median`` the median ratio.
"""

from __future__ import annotations

import sys
import time
import traceback
from collections import Counter
from dataclasses import asdict, replace
from pathlib import Path
from typing import Protocol, cast

import numpy as np

from picker.bench.align import BENCH_NOISE_PX
from picker.bench.cycle import cycle_bounds, record_moves
from picker.bench.trials import BENCH_PERTURBATION, pixel_noise, with_perturbed_beliefs
from picker.interfaces import Rig, WorldSource
from picker.paths import data_path, default_scene_path
from picker.sim.scene import Scene, at_speed, load_scene
from picker.sim.world import World
from picker.task.bins import capacity
from picker.task.config import Table
from picker.task.feasibility import check_block
from picker.task.launch import load_detector, make_request
from picker.task.machine import PickAndPlace
from picker.task.motion import Mover
from picker.task.report import RunReport
from picker.task.states import State


class TruthRig(Rig, WorldSource, Protocol):
    """A rig on the simulator (in-process or HIL): the world it simulates is the truth."""


def _rig(scene: Scene, seed: int, arm: str | None, hil: bool, rng: np.random.Generator) -> TruthRig:
    """The rig, its controller believing the perturbed arm and camera models."""
    from picker.rigs.checks import rig_parts
    from picker.rigs.open import open_rig

    parts = rig_parts("hil" if hil else "sim", scene, seed, arm=arm)
    return cast(TruthRig, open_rig(with_perturbed_beliefs(parts, BENCH_PERTURBATION, rng)))


def stacked_blocks(world: World) -> set[int]:
    """Ids of the blocks in a bin whose outline overlaps another's there (one rests on the
    other: the simulator drops a released block flat, so an overlap is a stack)."""
    from picker.sim.world import block_outline, squares_apart

    inside = [b for b in world.blocks if b.in_bin is not None]
    out: set[int] = set()
    for i, a in enumerate(inside):
        for b in inside[i + 1 :]:
            if a.in_bin == b.in_bin and not squares_apart(block_outline(a), block_outline(b), 0):
                out |= {a.id, b.id}
    return out


def misplaced_blocks(world: World, truth_bins: dict[str, str]) -> list[dict]:
    """The blocks resting in another class's bin (``truth_bins``: class -> its bin's name),
    as failure entries: the task believes them placed, only the simulator knows."""
    return [
        {"block": f"{b.label} (sim id {b.id})", "state": "placed",
         "reason": f"in the {b.in_bin}, not the {truth_bins[b.label]}"}
        for b in world.blocks
        if b.in_bin is not None and b.in_bin != truth_bins[b.label]
    ]  # fmt: skip


def truly_full(report: RunReport, world: World, table: Table) -> int:
    """Blocks the task turned away from a full bin that the truth says did not fit.

    A bin of capacity c for class L turns away at most ``n_L - c`` of the ``n_L`` true L
    blocks; more means blocks were misnamed L (they are failures, left in ``feasible``).
    """
    turned = Counter(
        b.bin for b in report.blocks if b.outcome == "failed" and "is full" in b.reason
    )
    true_n = Counter(b.label for b in world.blocks)
    return sum(
        min(k, max(0, true_n[bin_.label] - capacity(bin_, table.block_side)))
        for bin_ in table.bins
        if (k := turned[bin_.name])
    )


def unseen_blocks(
    mover: Mover, q0: np.ndarray, world: World, report: RunReport, table: Table
) -> tuple[int, list[dict]]:
    """The blocks the task never saw: how many are infeasible, and the others as failures.

    Unseen: still on the table and farther than one block side from every block the report
    names (its ``xy`` is where the task saw it). Each is put through ``check_block`` at its
    true pose as if the survey had seen it, so a block out of reach is not scored against
    the task for going unseen, and a reachable one is. ``mover``: the task's (the
    controller's model); ``q0``: the joint seed of its solves.
    """
    side = table.block_side
    seen = np.array([b.xy for b in report.blocks]).reshape(-1, 2)
    n_infeasible, fails = 0, []
    for b in world.blocks:
        xy = b.T_world_block[:2, 3]
        if b.in_bin is not None or b.held:
            continue
        if len(seen) and float(np.min(np.linalg.norm(seen - xy, axis=1))) <= side:
            continue
        R = b.T_world_block[:3, :3]
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        bin_xy = np.array(next(p.center for p in table.bins if p.label == b.label))
        if check_block(mover, xy, yaw, side, bin_xy, q0).ok:
            r = float(np.hypot(*xy))
            fails.append({"block": f"{b.label} (sim id {b.id})", "state": "SURVEY",
                          "reason": f"never seen (feasible; r = {r:.3f} m)"})  # fmt: skip
        else:
            n_infeasible += 1
    return n_infeasible, fails


def trial_scene(base: Scene, rng: np.random.Generator, default: bool = True) -> Scene:
    """The default scene cut to 3 random classes x 2 blocks, or the given scene as it is."""
    if not default:
        return base
    classes = tuple(str(c) for c in rng.choice(base.classes, 3, replace=False))
    return replace(base, block_count=(6, 6), classes=classes)


def run_pick_trial(
    seed: int,
    arm: str | None,
    hil: bool,
    detector,
    detector_spec: str,
    scene: Path | None = None,
    moving: float | None = None,
) -> dict:
    """One sorting task; returns its scores (see the module docstring). ``moving``: the
    table's speed [m/s] (the scene's ``[motion]``; default scene ``sim/turntable.toml``)."""
    base = at_speed(load_scene(scene or _scene_path(moving)), moving)
    rng = np.random.default_rng(seed + 7_000_001)
    scene_ = trial_scene(base, rng, scene is None)
    t_wall = time.perf_counter()
    rig = _rig(scene_, seed, arm, hil, rng)
    with rig:
        table = Table.from_scene(scene_)
        det = detector if detector is not None else load_detector(detector_spec, rig)
        task = PickAndPlace(
            rig, det, table, make_request(table, None, None, None),
            measure=pixel_noise(BENCH_NOISE_PX, rng),
        )  # fmt: skip
        # each move keyed by the block whose cycle it is in, as its phase_s are; the
        # aligner's commands left out (the bound's alignment takes no time)
        moves = record_moves(
            rig.arm,
            lambda: getattr(task._current, "name", None),
            lambda: task._state is State.ALIGN,
        )
        report = task.run()
        truth_bins = {b.label: b.name for b in scene_.bins}
        stacked = stacked_blocks(rig.world)
        placed = sum(
            b.in_bin == truth_bins[b.label] and b.id not in stacked for b in rig.world.blocks
        )
        n = len(rig.world.blocks)
        wrong_bin = [{"seed": seed, **w} for w in misplaced_blocks(rig.world, truth_bins)]
        unseen_out, unseen = unseen_blocks(task.mover, rig.q_home, rig.world, report, table)
    infeasible = sum(b.outcome == "infeasible" for b in report.blocks) + unseen_out
    full = truly_full(report, rig.world, table)
    fails = [
        {"seed": seed, "block": b.name, "state": b.failed_in, "reason": b.reason}
        for b in report.blocks
        if b.outcome == "failed"
    ]
    fails += wrong_bin  # the report believes these placed: only the truth knows
    fails += [{"seed": seed, **u} for u in unseen]
    if report.state == "FAULT":
        fails.append({"seed": seed, "block": None, "state": "FAULT", "reason": report.reason})
    done = [b for b in report.blocks if b.outcome == "placed"]
    per_block = [sum(b.phase_s.values()) for b in done]
    survey = report.sim_s - sum(sum(b.phase_s.values()) for b in report.blocks)
    share = survey / max(len(per_block), 1)
    bounds = cycle_bounds(moves, [b.name for b in done], rig.servo_map, table.block_side)
    return {
        "placed": placed,
        "feasible": n - infeasible - full,
        "infeasible": infeasible,
        "unseen_infeasible": unseen_out,
        "bin_full": full,
        "stacked": len(stacked),
        "blocks": n,
        "completed": report.state == "DONE" and placed == n - infeasible - full,
        "block_s": [t + share for t in per_block],
        # per placed block: its states' times and its share of the survey (as in block_s)
        "phase_s": [{"survey": share, **b.phase_s} for b in done],
        "bound_s": bounds,
        "task_sim_s": report.sim_s,
        "failures": fails,
        "wall_s": time.perf_counter() - t_wall,
    }


def phase_medians(phases: list[dict[str, float]]) -> dict[str, float]:
    """Median time [s] of each phase over the placed blocks (a phase a block never went
    through counts 0 for it), survey share first, then in the machine's state order."""
    order = ["survey", *(s.value for s in State)]
    names = sorted(
        {k for p in phases for k in p},
        key=lambda k: (k not in order, order.index(k) if k in order else 0, k),
    )
    return {k: round(float(np.median([p.get(k, 0.0) for p in phases])), 3) for k in names}


def cycle_summary(
    block_s: list[float], phases: list[dict[str, float]], bounds: list[float]
) -> dict:
    """The block cycle's parts: per-phase medians, the lower bound's median
    (:mod:`picker.bench.cycle`) and the median of each block's cycle over its bound."""
    if not block_s:
        return {
            "phase_s_median": {},
            "cycle_bound_s_median": None,
            "block_s_over_bound_median": None,
        }
    ratio = [t / b for t, b in zip(block_s, bounds, strict=True) if b > 0]
    return {
        "phase_s_median": phase_medians(phases),
        "cycle_bound_s_median": round(float(np.median(bounds)), 3),
        "block_s_over_bound_median": round(float(np.median(ratio)), 3) if ratio else None,
    }


def _scene_path(moving: float | None) -> Path:
    return default_scene_path() if moving is None else data_path("sim", "turntable.toml")


def bench_pick(
    trials: int = 30,
    seed: int = 0,
    arm: str | None = None,
    hil: bool = False,
    detector: str = "blocks",
    progress: bool = True,
    scene: Path | None = None,
    moving: float | None = None,
) -> dict:
    """Sorting tasks on randomised tables (see the module docstring); one JSON-ready dict."""
    if scene is not None or moving is not None:
        # a bad file is one error before any trial, not one per trial
        at_speed(load_scene(scene or _scene_path(moving)), moving)
    det = None if detector == "truth" else load_detector(detector, None)  # type: ignore[arg-type]
    counts = ("placed", "feasible", "infeasible", "unseen_infeasible", "bin_full", "stacked")
    tot = dict.fromkeys((*counts, "blocks"), 0)
    completed = unhandled = 0
    block_s: list[float] = []
    phases: list[dict[str, float]] = []
    bounds: list[float] = []
    task_s: list[float] = []
    sizes: list[int] = []
    failures: list[dict] = []
    walls: list[float] = []
    for i in range(trials):
        try:
            r = run_pick_trial(seed + i, arm, hil, det, detector, scene, moving)
        except Exception as e:  # the target is none: count it, keep going
            unhandled += 1
            failures.append(
                {"seed": seed + i, "block": None, "state": "unhandled",
                 "reason": "".join(traceback.format_exception_only(e)).strip()}
            )  # fmt: skip
            continue
        for k in tot:
            tot[k] += r[k]
        completed += r["completed"]
        block_s += r["block_s"]
        phases += r["phase_s"]
        bounds += r["bound_s"]
        task_s.append(r["task_sim_s"])
        sizes.append(r["blocks"])
        failures += r["failures"]
        walls.append(r["wall_s"])
        if progress:
            print(
                f"\rbench pick: task {i + 1}/{trials}, placed {tot['placed']}/{tot['feasible']}",
                end="", file=sys.stderr,
            )  # fmt: skip
    if progress:
        print(file=sys.stderr)
    return {
        "arm": arm or "arm4",
        "hil": hil,
        "scene": str(scene) if scene is not None else None,
        "moving_m_s": moving,
        "trials": trials,
        "blocks_placed_rate": round(tot["placed"] / tot["feasible"], 4)
        if tot["feasible"]
        else None,
        "tasks_completed_rate": round(completed / trials, 4) if trials else None,
        "block_s_median": round(float(np.median(block_s)), 3) if block_s else None,
        **cycle_summary(block_s, phases, bounds),
        "task_sim_s_max": round(max(task_s), 1) if task_s else None,
        "tasks_blocks_sim_s": [[n, round(t, 1)] for n, t in zip(sizes, task_s, strict=True)],
        **tot,
        "unhandled_exceptions": unhandled,
        "failures": failures,
        "wall_s_per_task": round(float(np.mean(walls)), 2) if walls else None,
        "detector": detector,
        "pixel_noise_px": BENCH_NOISE_PX,
        "perturbation": {k: round(v, 5) for k, v in asdict(BENCH_PERTURBATION).items()},
    }
