"""``picker bench soak``: sorting tasks with a fault injected at a random moment, resumed.

Each task: a table of 3 of the scene's classes, 2 blocks each (as ``bench pick``), drawn
from seed ``seed + i``; one fault (:mod:`picker.bench.faults`, the kinds in turn, the moment
at random) fires during the first run; the run ends (FAULT, or DONE where the task copes on
its own), its report is read back from the file it wrote, the fault is taken away, and the
run is resumed from that report (``--resume``: placed blocks are left alone, the rest are
surveyed again) until it ends DONE or ``max_resumes`` resumes are spent.

Scored on the simulator's truth:

- ``unhandled_exceptions``: anything but a report out of a run (target 0).
- ``limit_violations``: a joint outside its limits, or the fingertips or camera below the
  table margin, at any moment of the simulated arm (every sim step) or in any motion step
  of the emulated servos (HIL), seen on the *true* arm, not by the controller (target 0).
- ``lost_reports``: a run whose report file is missing or unreadable after the fault, so
  that it could not be resumed (target 0).
- ``blocks_placed_rate``: blocks in the bin of their true class / feasible blocks, after the
  resumes (target >= 0.98).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from picker.bench.faults import FAULT_KINDS, FaultInjector, FaultPlan
from picker.bench.pick import trial_scene
from picker.errors import ConfigError
from picker.kinematics import ArmModel
from picker.paths import default_scene_path
from picker.sim.scene import Scene, load_scene
from picker.task.config import Table, TaskConfig
from picker.task.interrupts import sigterm_raises
from picker.task.launch import load_detector, make_request
from picker.task.resume import load_run_report

if TYPE_CHECKING:
    from picker.rigs.hil import HilRig
    from picker.rigs.sim import SimRig


class LimitAudit:
    """Checks every joint vector the true arm takes against its limits and the table.

    Args:
        model: the true arm (limits, FK).
        margin: least height of the fingertips (tool frame) and camera above the table [m].
        tol: slack for the servos' quantisation and the IK's convergence [rad, m].
    """

    def __init__(self, model: ArmModel, margin: float, tol: float = 2e-3) -> None:
        self.model, self.margin, self.tol = model, margin, tol
        self.violations: list[str] = []
        self.samples = 0

    def __call__(self, q: np.ndarray) -> None:
        self.samples += 1
        m, q = self.model, np.asarray(q, float)
        bad = np.flatnonzero((q < m.lower - self.tol) | (q > m.upper + self.tol))
        for j in bad:
            self.violations.append(f"joint {j} at {q[j]:.4f} rad outside its limits")
        for frame in ("tool", "camera"):
            z = float(m.fk(q, frame)[2, 3])
            if z < self.margin - self.tol:
                self.violations.append(f"{frame} {z * 1000:.1f} mm above the table")


def _open_rig(scene: Scene, seed: int, arm: str | None, hil: bool) -> SimRig | HilRig:
    from picker.rigs.checks import rig_parts
    from picker.rigs.open import open_rig

    return cast(
        "SimRig | HilRig", open_rig(rig_parts("hil" if hil else "sim", scene, seed, arm=arm))
    )


def _report_lost(path: Path) -> bool:
    """The run left no report that ``--resume`` can read."""
    try:
        load_run_report(path)
    except ConfigError:
        return True
    return False


def _placed_on_truth(rig, scene: Scene) -> tuple[int, int]:
    """(blocks in the bin of their true class, blocks on the table) from the world."""
    bins = {b.label: b.name for b in scene.bins}
    blocks = rig.world.blocks
    return sum(b.in_bin == bins[b.label] for b in blocks), len(blocks)


def soak_task(
    i: int, seed: int, kind: str, arm: str | None, hil: bool, detector, work: Path,
    max_resumes: int = 3,
) -> dict:  # fmt: skip
    """One task with one fault, resumed until DONE (see the module docstring)."""
    from picker.task.launch import resume_task, run_task

    rng = np.random.default_rng(seed + 9_000_017)
    scene = trial_scene(load_scene(default_scene_path()), rng)
    table = Table.from_scene(scene)
    request = make_request(table, None, None, None)
    report_path = work / f"task_{i:03d}.json"
    cfg = TaskConfig()
    out: dict = {"seed": seed, "fault": kind, "fired_in": "", "runs": [], "violations": []}
    rig, resumed = _open_rig(scene, seed, arm, hil), False
    injector: FaultInjector | None = FaultInjector(rig, FaultPlan.draw(kind, rig, rng))
    for run in range(max_resumes + 1):
        # the soak's rigs are not miscalibrated: the controller's model is the true arm
        audit = LimitAudit(rig.model, cfg.table_margin)
        rig.drills.watch_joints(audit)
        with sigterm_raises():
            if not resumed:
                res = run_task(rig, table, request, detector, cfg=cfg, listener=injector,
                               report_path=report_path)  # fmt: skip
            else:
                res = resume_task(rig, table, request, report_path, detector, cfg=cfg)
        out["violations"] += audit.violations[:5]
        if injector is not None:
            out["fired_in"] = injector.fired_in
            injector = None
        rep = res.report
        out["runs"].append({"state": rep.state, "reason": rep.reason[:200], "exit": res.exit_code})
        placed, n = _placed_on_truth(rig, scene)
        infeasible = sum(b.outcome == "infeasible" for b in rep.blocks)
        if rep.state == "DONE" and not any(b.outcome == "failed" for b in rep.blocks):
            break
        if _report_lost(report_path):
            out["lost_report"] = True
            break
        if run == max_resumes:
            break
        rig, resumed = _open_rig(scene, seed, arm, hil), True  # a new process, as after a stop
    out.update(placed=placed, blocks=n, infeasible=infeasible)
    out["failed_blocks"] = [
        f"{b.name} in {b.failed_in}: {b.reason[:160]}" for b in rep.blocks if b.outcome == "failed"
    ]
    out["final_state"] = out["runs"][-1]["state"]
    return out


def kinds_for(hil: bool) -> tuple[str, ...]:
    """The faults a backend can have (a lost port needs the serial line of ``--hil``)."""
    return FAULT_KINDS if hil else tuple(k for k in FAULT_KINDS if k != "port_lost")


def bench_soak(
    tasks: int = 50,
    seed: int = 0,
    arm: str | None = None,
    hil: bool = False,
    detector: str = "blocks",
    log: Path | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """``tasks`` faulted and resumed tasks (see the module docstring); a JSON-ready dict.

    Args:
        log: a JSON-lines file, one line per finished task; with ``resume``, the tasks it
            holds are counted and not run again (a long soak continues where it stopped).
    """
    det = load_detector(detector, None) if detector != "truth" else "truth"
    kinds = kinds_for(hil)
    done: list[dict] = []
    if log is not None and resume and log.exists():
        done = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    todo = [i for i in range(len(done), tasks)]
    unhandled: list[dict] = [d for d in done if "unhandled" in d]
    with tempfile.TemporaryDirectory(prefix="picker-soak-") as tmp:
        for i in todo:
            t0 = time.perf_counter()
            kind = kinds[i % len(kinds)]
            try:
                r = soak_task(i, seed + i, kind, arm, hil, det, Path(tmp))
            except Exception as e:  # the target is none: count it, keep going
                r = {"seed": seed + i, "fault": kind,
                     "unhandled": "".join(traceback.format_exception_only(e)).strip()}  # fmt: skip
                unhandled.append(r)
            r["wall_s"] = round(time.perf_counter() - t0, 1)
            done.append(r)
            if log is not None:
                with log.open("a") as f:
                    f.write(json.dumps(r) + "\n")
            if progress:
                ok = sum(d.get("placed", 0) for d in done)
                print(f"\rbench soak: task {i + 1}/{tasks} ({kind}), placed {ok} so far",
                      end="", file=sys.stderr)  # fmt: skip
    if progress:
        print(file=sys.stderr)
    return summarize(done, hil, arm, detector)


def summarize(done: list[dict], hil: bool, arm: str | None, detector: str) -> dict:
    """The soak's JSON from its per-task results."""
    ran = [d for d in done if "unhandled" not in d]
    placed = sum(d["placed"] for d in ran)
    feasible = sum(d["blocks"] - d["infeasible"] for d in ran)
    return {
        "arm": arm or "arm4",
        "hil": hil,
        "tasks": len(done),
        "faults": dict(Counter(d["fault"] for d in done)),
        "faults_fired": dict(Counter(d["fault"] for d in ran if d.get("fired_in"))),
        "ended_in": dict(Counter(d["runs"][0]["state"] for d in ran)),
        "final_state": dict(Counter(d["final_state"] for d in ran)),
        "resumes": sum(len(d["runs"]) - 1 for d in ran),
        "unhandled_exceptions": len(done) - len(ran),
        "limit_violations": sum(len(d["violations"]) for d in ran),
        "lost_reports": sum(bool(d.get("lost_report")) for d in ran),
        "blocks_placed_rate": round(placed / feasible, 4) if feasible else None,
        "placed": placed,
        "feasible": feasible,
        "detector": detector,
        "wall_s_per_task": round(float(np.mean([d["wall_s"] for d in done])), 1) if done else None,
        "failures": [
            {"seed": d["seed"], "fault": d["fault"], "runs": d.get("runs"),
             "failed_blocks": d.get("failed_blocks"),
             "unhandled": d.get("unhandled"), "violations": d.get("violations")}
            for d in done
            if "unhandled" in d or d["violations"] or d["placed"] < d["blocks"] - d["infeasible"]
        ],
    }  # fmt: skip
