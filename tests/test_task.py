"""The pick-and-place task on the simulated rig: sorting, and every failure it must handle.

Most tests detect with the simulator's ground truth (``TruthDetector``) so that they test
the task's logic, not the detector; ``test_sorts_with_the_shipped_detector`` runs the whole
pipeline with the trained Faster R-CNN.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.cli import main
from picker.paths import data_path
from picker.rigs.sim import make_rig
from picker.rigs.truth_detector import TruthDetector
from picker.task.config import Request, Table, TaskConfig
from picker.task.launch import make_request, run_task
from picker.task.machine import PickAndPlace
from picker.task.order import plan_order, travel
from picker.task.states import TRANSITIONS, Event, State, graph

MODELS = data_path("models", "blocks")


class Drill:
    """A listener that acts when the machine enters a state (fault drills)."""

    def __init__(self, on_enter: dict[State, object]) -> None:
        self.on_enter = on_enter
        self.states: list[State] = []

    def transition(self, t, src, event, dst, reason) -> None:
        self.states.append(State(dst))
        act = self.on_enter.get(State(dst))
        if act is not None:
            act()

    def frame(self, frame, rig) -> None:
        pass

    def detections(self, frame, dets) -> None:
        pass

    def alignment(self, block, result) -> None:
        pass


def _task(seed: int = 1, arm: str = "arm4", request: Request | None = None, **kw):
    rig = make_rig(None, seed, arm=arm)
    table = Table.from_scene(rig.scene)
    req = request or make_request(table, None, None, None)
    return rig, PickAndPlace(rig, TruthDetector(rig.camera), table, req, **kw)


def _placed_right(rig) -> list[bool]:
    bins = {b.label: b.name for b in rig.scene.bins}
    return [b.in_bin == bins[b.label] for b in rig.world.blocks]


class TestTable:
    def test_every_state_can_fault_and_terminal_states_end(self) -> None:
        for s in State:
            if s in (State.DONE, State.FAULT):
                assert not any(a is s for a, _ in TRANSITIONS)
            else:
                assert TRANSITIONS[(s, Event.FAULT)] is State.FAULT
        reachable = {State.INIT} | set(TRANSITIONS.values())
        assert reachable == set(State)

    @pytest.mark.parametrize("fmt", ["mermaid", "dot"])
    def test_graph_is_drawn_from_the_table(self, fmt: str) -> None:
        text = graph(fmt)
        edges = [(a, b) for (a, _), b in TRANSITIONS.items() if b is not State.FAULT]
        for a, b in edges:
            assert f"{a.value} --> {b.value}" in text or f"{a.value} -> {b.value}" in text
        assert "FAULT" in text

    def test_run_graph_writes_the_file(self, tmp_path: Path) -> None:
        out = tmp_path / "states.dot"
        assert main(["run", "--graph", str(out)]) == 0
        assert out.read_text().startswith("digraph")


class TestOrder:
    def test_exact_against_brute_force(self) -> None:
        rng = np.random.default_rng(4)
        for _ in range(20):
            n = int(rng.integers(1, 7))
            blocks, bins = rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(-0.3, 0.3, (n, 2))
            order, length = plan_order([0.2, 0.0], blocks, bins)
            best = min(
                travel([0.2, 0.0], blocks, bins, p) for p in itertools.permutations(range(n))
            )
            assert sorted(order) == list(range(n))
            assert length == pytest.approx(best, abs=1e-12)


class TestSorting:
    @pytest.mark.parametrize("arm", ["arm4", "arm5"])
    def test_sorts_every_block_into_its_bin(self, arm: str) -> None:
        rig, task = _task(1, arm)
        report = task.run()
        assert report.state == "DONE", report.table()
        placed = [b for b in report.blocks if b.outcome == "placed"]
        infeasible = [b for b in report.blocks if b.outcome == "infeasible"]
        assert len(placed) + len(infeasible) == len(rig.world.blocks)
        assert sum(_placed_right(rig)) == len(placed)
        tol = TaskConfig().align_tol_px
        assert all(b.final_rms_px is not None and b.final_rms_px <= 2 * tol for b in placed)
        assert report.order and report.travel_m > 0
        assert [b.name for b in report.blocks[: len(report.order)]] == report.order  # pick order
        np.testing.assert_allclose(rig.arm.read_positions(), rig.q_home, atol=0.01)  # home

    def test_only_and_count(self) -> None:
        rig = make_rig(None, 2)
        label = rig.world.blocks[0].label
        table = Table.from_scene(rig.scene)
        req = make_request(table, None, label, 1)
        task = PickAndPlace(rig, TruthDetector(rig.camera), table, req)
        report = task.run()
        assert [b.label for b in report.blocks if b.outcome == "placed"] == [label]
        assert sum(b.in_bin is not None for b in rig.world.blocks) == 1

    def test_sort_map_sends_a_class_elsewhere(self) -> None:
        rig = make_rig(None, 1)
        table = Table.from_scene(rig.scene)
        label = rig.world.blocks[0].label
        other = next(b for b in table.bins if b.label != label)
        req = make_request(table, f"{label}={other.name}", label, None)
        PickAndPlace(rig, TruthDetector(rig.camera), table, req).run()
        assert {b.in_bin for b in rig.world.blocks if b.label == label} == {other.name}


class TestFailures:
    def test_requested_class_not_in_view(self) -> None:
        rig = make_rig(None, 1)
        missing = rig.world.blocks[0].label
        rig.world.blocks[:] = [b for b in rig.world.blocks if b.label != missing]
        table = Table.from_scene(rig.scene)
        res = run_task(rig, table, make_request(table, None, missing, None), "truth")
        assert res.report.state == "DONE" and res.exit_code == 1
        assert res.report.reason == f"no {missing} block in view after 3 survey poses"
        np.testing.assert_allclose(rig.arm.read_positions(), rig.q_home, atol=0.01)

    def test_covered_fiducial_resurveys_then_gives_up(self) -> None:
        """Cards over the fiducials whenever the arm aligns: each block is held and looked
        for again, re-surveyed up to the retry limit, then reported failed."""
        rig, task = _task(1)
        aligning = [False]
        orig = task._on_align_frame

        def on_frame(frame) -> None:
            if aligning[0]:
                for b in rig.camera.last_truth.in_view():
                    for u, v in b.fiducials_px:
                        cv2.circle(frame.image, (int(u), int(v)), 9, (128, 128, 128), -1)
            orig(frame)

        task._on_align_frame = on_frame

        def set_aligning(on: bool):
            return lambda: aligning.__setitem__(0, on)

        drill = Drill({State.ALIGN: set_aligning(True), State.HOME: set_aligning(False)})
        task.listener = drill
        report = task.run()
        assert report.state == "DONE", report.table()
        feasible = [b for b in report.blocks if b.outcome != "infeasible"]
        assert feasible and all(b.outcome == "failed" for b in feasible), report.table()
        assert all(b.reason.startswith("fiducials lost 3 times") for b in feasible)
        n = len(feasible) * (1 + TaskConfig().align_retries)
        assert drill.states.count(State.ALIGN) == n
        assert drill.states.count(State.HOME) == 1 + len(feasible) * TaskConfig().align_retries
        assert not any(b.in_bin for b in rig.world.blocks)

    def test_block_dropped_in_transport_is_resurveyed_and_placed(self) -> None:
        rig, task = _task(1)
        dropped = []

        def slip() -> None:
            if not dropped:
                dropped.append(rig.arm.slip())

        task.listener = Drill({State.TRANSPORT: slip})
        report = task.run()
        assert dropped[0] is not None
        assert any("dropped" in e for e in report.events)
        assert report.state == "DONE"
        assert sum(_placed_right(rig)) == sum(b.outcome == "placed" for b in report.blocks)

    def test_empty_grasp_is_retried_once_then_reported(self) -> None:
        """The block slides aside whenever the fingers close on it: open, retry, report."""
        rig, task = _task(1, request=None)
        state = {"block": None}

        def whisk() -> None:
            target = np.array(task._current.xy)
            b = min(
                (b for b in rig.world.blocks if b.in_bin is None),
                key=lambda b: float(np.linalg.norm(b.T_world_block[:2, 3] - target)),
            )
            real_set = rig.arm.set_gripper

            def set_gripper(opening: float) -> None:
                if opening < b.side:  # as the fingers close, the block slides 15 mm aside
                    b.T_world_block[:3, 3] += b.T_world_block[:3, 1] * 0.015
                    state["block"] = b
                    rig.arm.set_gripper = real_set
                real_set(opening)

            rig.arm.set_gripper = set_gripper

        task.listener = Drill({State.GRASP: whisk})
        report = task.run()
        failed = [b for b in report.blocks if b.outcome == "failed"]
        assert failed, report.table()
        assert all(b.reason.startswith("grasp not verified") for b in failed), report.table()
        assert sum("aligning again" in e for e in report.events) == len(failed)  # once each
        assert not any(b.in_bin for b in rig.world.blocks)

    def test_servo_alarm_faults_and_stops(self) -> None:
        rig, task = _task(1)
        task.listener = Drill({State.LIFT: lambda: rig.arm.inject_alarm(2, "overload")})
        report = task.run()
        assert report.state == "FAULT"
        assert "overload" in report.reason and "servo 2" in report.reason
        assert not rig.arm.is_moving()
        table = Table.from_scene(rig.scene)
        del table

    def test_frozen_camera_faults(self) -> None:
        rig, task = _task(1)
        cam = rig.camera
        frozen: list = []
        real_read = cam.read

        def read():
            if frozen:
                return frozen[0]
            f = real_read()
            if cam._index > 12:  # frozen once alignment is under way
                frozen.append(f)
            return f

        cam.read = read
        report = task.run()
        assert report.state == "FAULT"
        assert "no fresh camera frame" in report.reason

    def test_unsafe_command_is_refused(self) -> None:
        from picker.task.motion import Mover, UnsafeCommandError, tool_down

        rig = make_rig(None, 1)
        m = Mover(rig, TaskConfig())
        q_low = m.solve_tool(tool_down(0.2, 0.0, 0.0015, 0.0), rig.q_home)  # fingertips 1.5 mm
        with pytest.raises(UnsafeCommandError, match="fingertips would be 1.5 mm above"):
            m.move(q_low, "test")
        q_out = rig.q_home.copy()
        q_out[1] = rig.model.upper[1] + 0.1
        with pytest.raises(UnsafeCommandError, match="outside its limits"):
            m.check(q_out)


def test_sigint_stops_safely_with_exit_130(tmp_path: Path) -> None:
    """Ctrl-C while the arm servos on a block: the HIL rig (real time, so the interrupt
    lands mid-alignment; the simulated rig can finish before the signal arrives)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = ["run", "--hil", "--seed", "1", "--detector", "truth", "--count", "1", "--log-json"]
    p = subprocess.Popen(
        [sys.executable, "-m", "picker", *cmd],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        # a launcher without job control leaves SIGINT ignored in its children
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    assert p.stderr is not None
    for line in p.stderr:  # wait until it is moving a block
        if '"to": "ALIGN"' in line:
            break
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err[-2000:]
    assert "final state FAULT: interrupted (Ctrl-C)" in out
    assert "Traceback" not in err


@pytest.mark.skipif(not (MODELS / "model.pt").exists(), reason="no shipped detector weights")
def test_sorts_with_the_shipped_detector(tmp_path: Path, capsys) -> None:
    rrd = tmp_path / "run.rrd"
    code = main(
        ["run", "--sim", "--seed", "1", "--json", "--quiet", "--figures", str(tmp_path),
         "--rerun-save", str(rrd)]
    )  # fmt: skip
    io = capsys.readouterr()
    r = json.loads(io.out)
    assert code == 0, r
    assert r["state"] == "DONE" and r["placed"] >= 3
    # where the figures and the recording went (stderr beside --json), as make demo shows
    assert f"alignment figure(s) to {tmp_path}/" in io.err
    assert f"wrote the recording {rrd} (open it with: rerun {rrd})" in io.err
    assert all(b["outcome"] == "placed" for b in r["blocks"] if b["outcome"] != "infeasible")
    assert len(r["figures"]) == r["placed"]
    assert 0 < rrd.stat().st_size < 20e6


def test_hil_short_sort() -> None:
    from picker.rigs.hil import make_hil_rig

    """``--count 1`` on the HIL rig: one block placed, the others seen are
    ``not_requested`` (not failures), exit 0."""
    rig = make_hil_rig(None, 1, latency_ms=40.0)
    table = Table.from_scene(rig.scene)
    cfg = TaskConfig(survey_yaws=(0.0,))
    res = run_task(rig, table, make_request(table, None, None, 1), "truth", cfg=cfg)
    assert res.report.state == "DONE", res.report.table()
    assert res.exit_code == 0, res.report.table()
    outcomes = [b.outcome for b in res.report.blocks]
    assert outcomes.count("placed") == 1 and "failed" not in outcomes, res.report.table()
    assert "not_requested" in outcomes
    placed = next(b for b in res.report.blocks if b.outcome == "placed")
    assert [b.in_bin for b in rig.world.blocks if b.in_bin] == [f"{placed.label} bin"]
    assert math.isfinite(res.report.sim_s)
