"""What a request means: blocks outside ``--only``/``--count`` are ``not_requested`` (not
failures, not in the rate), and the exit code is 0 when the request is met.

The planning tests feed the planner sightings made from the simulator's truth (no run), so
they are fast; one end-to-end run checks the command's report and exit code.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from picker.cli import main
from picker.rigs.sim import make_rig
from picker.task.config import Table, TaskConfig
from picker.task.launch import EXIT_INCOMPLETE, EXIT_OK, exit_code, make_request
from picker.task.locate import Sighting
from picker.task.motion import Mover
from picker.task.plan import plan_blocks
from picker.task.report import RunReport


def _truth_sightings(rig) -> list[Sighting]:
    out = []
    for b in rig.world.blocks:
        xy = (np.linalg.inv(rig.world.T_world_base) @ b.T_world_block)[:2, 3]
        out.append(Sighting(b.label, 1.0, (0, 0, 1, 1), xy.copy(), b.yaw, True))
    return out


def _plan(seed: int, only: str | None, count: int | None):
    rig = make_rig(None, seed)
    table = Table.from_scene(rig.scene)
    request = make_request(table, None, only, count)
    report = RunReport()
    mover = Mover(rig, TaskConfig())
    q0 = rig.q_home
    queue = plan_blocks(
        report, _truth_sightings(rig), table, request, mover, q0,
        rig.model.fk(q0, "tool")[:2, 3], "after 3 survey poses",
    )  # fmt: skip
    return rig, request, report, queue


def test_blocks_beyond_count_are_not_requested() -> None:
    rig, request, report, queue = _plan(7, None, 2)
    assert len(rig.world.blocks) == 5
    assert len(queue) == 2
    cut = [b for b in report.blocks if b.outcome == "not_requested"]
    assert len(cut) == 5 - 2 - sum(b.outcome == "infeasible" for b in report.blocks)
    assert all(b.reason.startswith("beyond --count 2") for b in cut)
    for b in queue:  # as the run would leave them
        b.outcome = "placed"
    assert [b.outcome for b in report.requested].count("placed") == 2
    assert exit_code(report, False, request) == EXIT_OK
    assert "2 of 2 requested blocks placed (3 not requested)" in report.table()


def test_blocks_of_other_classes_are_not_requested_with_only() -> None:
    rig = make_rig(None, 7)
    label = rig.world.blocks[0].label
    _, request, report, queue = _plan(7, label, None)
    others = [b for b in rig.world.blocks if b.label != label]
    assert others and {b.label for b in queue} == {label}
    skipped = [b for b in report.blocks if b.outcome == "not_requested"]
    assert sorted(b.label for b in skipped) == sorted(b.label for b in others)
    assert all(b.reason == f"--only {label}" for b in skipped)
    for b in queue:
        b.outcome = "placed"
    assert exit_code(report, False, request) == EXIT_OK


def test_a_failed_requested_block_still_fails_the_run() -> None:
    _, request, report, queue = _plan(7, None, 2)
    queue[0].outcome, queue[1].outcome = "placed", "failed"
    assert exit_code(report, False, request) == EXIT_INCOMPLETE


def test_run_count_reports_not_requested_and_exits_0(capsys) -> None:
    """``picker run --sim --seed 7 --count 1``: one block placed, the others reported
    ``not_requested`` (neither failed nor in the rate), exit 0; readable progress."""
    code = main(["run", "--sim", "--seed", "7", "--count", "1", "--detector", "truth", "--json"])
    io = capsys.readouterr()
    r = json.loads(io.out)
    progress = io.err.splitlines()
    for view in (1, 2, 3):
        pattern = rf"DETECT: \d blocks found in survey view {view}"
        assert any(re.search(pattern, s) for s in progress), io.err
    assert any(re.search(r"ALIGN \w+-\d: RMS [\d.]+ px in [\d.]+ s$", s) for s in progress)
    assert not any(s.startswith("{") for s in progress)
    assert r["time_base"] == "simulated"
    assert code == 0, r
    outcomes = sorted(b["outcome"] for b in r["blocks"])
    assert outcomes.count("placed") == 1 and "failed" not in outcomes, outcomes
    assert r["placed"] == 1 and r["requested"] == 1 + outcomes.count("infeasible")
    assert outcomes.count("not_requested") == len(outcomes) - r["requested"] >= 1


def _scene_with_bins(bins):
    from dataclasses import replace

    from picker.paths import default_scene_path
    from picker.sim.scene import load_scene

    scene = load_scene(default_scene_path())
    return replace(scene, bins=tuple(bins(scene.bins)))


def test_a_class_without_a_bin_is_refused_by_name() -> None:
    """Its blocks used to vanish from the report (and ``--only turtle`` said no turtle was
    in view although one was)."""
    from picker.errors import ConfigError

    scene = _scene_with_bins(lambda bins: [b for b in bins if b.label != "turtle"])
    assert "turtle" in scene.classes
    with pytest.raises(ConfigError, match=r"default.toml: bin: no bin for the class\(es\) turtle"):
        Table.from_scene(scene)


def test_two_bins_of_one_name_are_refused_by_name() -> None:
    from dataclasses import replace

    from picker.errors import ConfigError

    def rename(bins):
        return [replace(b, name="bin A") if i < 2 else b for i, b in enumerate(bins)]

    with pytest.raises(ConfigError, match="two bins are named 'bin A'"):
        Table.from_scene(_scene_with_bins(rename))


class _FarMislabel:
    """The truth, except that block ``bid`` reads as ``label`` until the arm aligns on it
    (a detector wrong from the survey poses, right up close)."""

    def __init__(self, rig, bid: int, label: str) -> None:
        self.rig, self.bid, self.label, self.close = rig, bid, label, False

    def detect(self, frame):
        from picker.detection.detector import Detection

        truth = self.rig.camera.last_truth
        out = []
        for b in truth.in_view() if truth is not None else []:
            if b.box_px is None or b.held:
                continue
            label = self.label if b.id == self.bid and not self.close else b.label
            out.append(Detection(tuple(float(v) for v in b.box_px), label, 1.0))
        return out

    # the listener half: close range from ALIGN on, far again on a new survey
    def transition(self, t, src, event, dst, reason) -> None:
        if dst in ("ALIGN", "HOME", "SELECT"):
            self.close = dst == "ALIGN"

    def frame(self, frame, rig) -> None: ...
    def detections(self, frame, dets) -> None: ...
    def alignment(self, block, result) -> None: ...


def test_a_block_of_another_class_up_close_is_not_requested() -> None:
    """``--only cat``: a fish the survey took for a cat is seen as a fish when aligned on:
    ``not_requested`` (not a failure), the cats placed, exit 0."""
    from picker.task.launch import run_task

    rig = make_rig(None, 7)
    fish = next(b for b in rig.world.blocks if b.label == "fish")
    table = Table.from_scene(rig.scene)
    det = _FarMislabel(rig, fish.id, "cat")
    res = run_task(rig, table, make_request(table, None, "cat", None), det, listener=det)
    r = res.report
    up_close = [b for b in r.blocks if "at close range it is a fish" in b.reason]
    assert len(up_close) == 1 and up_close[0].outcome == "not_requested", r.table()
    cats = [b for b in rig.world.blocks if b.label == "cat"]
    assert all(b.in_bin == "cat bin" for b in cats) and fish.in_bin is None
    assert res.exit_code == 0, r.table()
