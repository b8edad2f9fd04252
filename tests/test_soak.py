"""The fault soak (picker bench soak): its witness of the arm's limits, its resume of a
long soak, its scoring, and one faulted task resumed to the end on the simulated rig."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from picker.bench.soak import LimitAudit, bench_soak, kinds_for, soak_task, summarize
from picker.cli import main
from picker.rigs.sim import make_rig


class TestLimitAudit:
    def test_survey_pose_is_clean(self) -> None:
        rig = make_rig(None, 1)
        audit = LimitAudit(rig.model, 0.004)
        audit(rig.q_home)
        assert audit.violations == [] and audit.samples == 1

    def test_joint_past_its_limit_is_named(self) -> None:
        rig = make_rig(None, 1)
        audit = LimitAudit(rig.model, 0.004)
        q = rig.q_home.copy()
        q[1] = rig.model.upper[1] + 0.01
        audit(q)
        assert any(v.startswith("joint 1 at") for v in audit.violations)

    def test_fingertips_below_the_margin_are_caught(self) -> None:
        from picker.task.config import TaskConfig
        from picker.task.motion import Mover, tool_down

        rig = make_rig(None, 1)
        q = Mover(rig, TaskConfig()).solve_tool(tool_down(0.2, 0.0, 0.001, 0.0), rig.q_home)
        audit = LimitAudit(rig.model, 0.004)
        audit(q)
        assert any(v.startswith("tool 1.0 mm") for v in audit.violations), audit.violations


def test_a_lost_port_is_only_for_hil() -> None:
    assert "port_lost" in kinds_for(True) and "port_lost" not in kinds_for(False)


def _done(seed: int, placed: int, **kw) -> dict:
    d = {
        "seed": seed,
        "fault": "sigterm",
        "fired_in": "ALIGN",
        "violations": [],
        "runs": [{"state": "FAULT", "reason": "", "exit": 143}, {"state": "DONE"}],
        "placed": placed,
        "blocks": 6,
        "infeasible": 1,
        "final_state": "DONE",
        "wall_s": 2.0,
    }
    d.update(kw)
    return d  # fmt: skip


def test_summary_scores_the_truth() -> None:
    s = summarize(
        [_done(0, 5), _done(1, 4, lost_report=True), {"seed": 2, "fault": "x", "unhandled":
         "ValueError: boom", "wall_s": 1.0}], hil=True, arm=None, detector="truth",
    )  # fmt: skip
    assert s["tasks"] == 3 and s["unhandled_exceptions"] == 1 and s["lost_reports"] == 1
    assert s["blocks_placed_rate"] == round(9 / 10, 4)
    assert s["ended_in"] == {"FAULT": 2} and s["resumes"] == 2
    assert [f["seed"] for f in s["failures"]] == [1, 2]


def test_resume_counts_the_logged_tasks_without_running_them(tmp_path: Path) -> None:
    log = tmp_path / "soak.jsonl"
    log.write_text(json.dumps(_done(0, 5)) + "\n" + json.dumps(_done(1, 5)) + "\n")
    s = bench_soak(2, log=log, resume=True, detector="truth", progress=False)
    assert s["tasks"] == 2 and s["placed"] == 10


def test_cli_refuses_to_overwrite_a_log(tmp_path: Path, capsys) -> None:
    log = tmp_path / "soak.jsonl"
    log.write_text("")
    assert main(["bench", "soak", "--tasks", "1", "--log", str(log)]) == 2
    assert "add --resume" in capsys.readouterr().err


def test_sigterm_mid_task_is_resumed_to_every_block_placed(tmp_path: Path) -> None:
    """SIGTERM lands in this process mid-run: FAULT (143), report on disk, resumed, DONE."""
    r = soak_task(0, 100, "sigterm", None, False, "truth", tmp_path)
    assert r["fired_in"]
    assert r["runs"][0]["state"] == "FAULT" and r["runs"][0]["exit"] == 143
    assert r["final_state"] == "DONE" and r["violations"] == []
    assert r["placed"] == r["blocks"] - r["infeasible"] > 0
    assert np.isfinite(r["placed"])
