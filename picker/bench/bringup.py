"""``picker bench bringup``: bring-up on random truths, scored against each truth.

Trial ``i`` draws a truth (``--truth random --seed S+i``: horn offsets up to 120 ticks,
focal length up to 6 %, k1 up to 0.1, mount up to 6 mm and 4 degrees), brings the
simulated (or HIL) arm up into a scratch rig folder, and compares what the bring-up wrote
with the truth: the worst joint offset error [ticks], focal length error [%], mount error
[mm, deg]; its rig-clock time. Then the default table of seed ``S+i`` is sorted twice on
the same simulated hardware: with the brought-up rig file, and (the baseline, what
calibration buys) with the nominal files. ``blocks_placed_rate``: blocks in the bin of
their class (the simulator's truth) over the blocks not reported infeasible.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from picker.bringup import bring_up, new_setup
from picker.paths import data_path, default_scene_path
from picker.rigs.open import open_rig
from picker.rigs.spec import RigSpec, load_rig_spec

__all__ = ["bench_bringup", "bringup_trial", "sort_table"]

#: The issue's targets, reported beside the figures.
TARGETS = {
    "joint_offset_ticks_max": 2, "focal_error_percent_max": 0.3, "mount_error_mm_max": 1.0,
    "mount_error_deg_max": 0.3, "blocks_placed_rate": 0.98, "bringup_s_median": 600,
}  # fmt: skip


def sort_table(spec: RigSpec, seed: int) -> tuple[int, int]:
    """Sort the table of ``spec`` (its scene, world ``seed``): (placed in the right bin,
    blocks not reported infeasible)."""
    from picker.task.config import Table
    from picker.task.launch import make_request, run_task

    rig = open_rig(spec, seed)
    scene = rig.scene  # type: ignore[attr-defined]
    table = Table.from_scene(scene)
    report = run_task(rig, table, make_request(table, None, None, None), "truth").report
    bins = {b.label: b.name for b in scene.bins}
    blocks = rig.world.blocks  # type: ignore[attr-defined]
    placed = sum(b.in_bin == bins[b.label] for b in blocks)
    infeasible = sum(b.outcome == "infeasible" for b in report.blocks)
    return placed, len(blocks) - infeasible


def bringup_trial(seed: int, root: Path, hil: bool = False, table: bool = True) -> dict:
    """One random truth: bring-up, its errors, and (``table``) both table runs."""
    folder = root / f"truth{seed}"
    t_wall = time.perf_counter()
    setup = new_setup(
        folder, "hil" if hil else "sim", truth="random", seed=seed,
        scene=default_scene_path(), drawing=data_path("hardware", "arm4.toml"),
        detector="truth", log=lambda line: None,
    )  # fmt: skip
    state, ok = bring_up(setup, log=lambda line: None)
    d = {k: r.data for k, r in state.steps.items()}
    out: dict = {
        "seed": seed, "ok": ok,
        "failed_step": next((k for k, r in state.steps.items() if not r.passed), None),
        "joint_offset_ticks_max": d.get("joints", {}).get("error_ticks_max"),
        # the rig's lens: as the hand-eye step refined it, else as the lens step left it
        "focal_error_percent": d.get("hand-eye", {}).get(
            "focal_error_percent", d.get("intrinsics", {}).get("focal_error_percent")
        ),
        "mount_error_mm": d.get("hand-eye", {}).get("mount_error_mm"),
        "mount_error_deg": d.get("hand-eye", {}).get("mount_error_deg"),
        "bringup_s": sum(r.rig_s for r in state.steps.values()),
    }  # fmt: skip
    if table and ok:
        out["placed"], out["feasible"] = sort_table(load_rig_spec(setup.path("rig")), seed)
    if table:
        nominal = RigSpec(None, setup.backend, truth=str(setup.path("truth")), detector="truth")
        out["nominal_placed"], out["nominal_feasible"] = sort_table(nominal, seed)
    out["wall_s"] = round(time.perf_counter() - t_wall, 1)
    return out


def _worst(trials: list[dict], key: str) -> float | None:
    vals = [t[key] for t in trials if t.get(key) is not None]
    return round(float(max(vals)), 4) if vals else None


def _rate(trials: list[dict], placed: str, feasible: str) -> float | None:
    n = sum(t.get(feasible, 0) for t in trials)
    return round(sum(t.get(placed, 0) for t in trials) / n, 4) if n else None


def bench_bringup(trials: int, seed: int, hil: bool = False, pick: bool = True) -> dict:
    """``trials`` random truths from ``seed`` (module docstring); one JSON-ready dict."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="picker-bench-bringup-") as tmp:
        for i in range(trials):
            rows.append(bringup_trial(seed + i, Path(tmp), hil, pick))
            print(f"\rbench bringup: {i + 1}/{trials}", end="", file=sys.stderr)
    print(file=sys.stderr)
    times = [r["bringup_s"] for r in rows if r["ok"]]
    return {
        "trials": trials, "seed": seed, "hil": hil,
        "bringup_success_rate": round(sum(r["ok"] for r in rows) / trials, 4),
        "joint_offset_ticks_max": _worst(rows, "joint_offset_ticks_max"),
        "focal_error_percent_max": _worst(rows, "focal_error_percent"),
        "mount_error_mm_max": _worst(rows, "mount_error_mm"),
        "mount_error_deg_max": _worst(rows, "mount_error_deg"),
        "bringup_s_median": round(float(np.median(times)), 1) if times else None,
        "blocks_placed_rate": _rate(rows, "placed", "feasible"),
        "nominal_blocks_placed_rate": _rate(rows, "nominal_placed", "nominal_feasible"),
        "targets": TARGETS, "per_trial": rows,
    }  # fmt: skip
