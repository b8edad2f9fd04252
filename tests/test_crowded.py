"""The crowded table (sim/crowded.toml): 12-20 blocks over the reachable table, blocks that
may touch, survey views that cover it all, bins with a slot for every block, and the
bench's check that no block was set down on another."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from picker.bench.pick import misplaced_blocks, stacked_blocks, truly_full
from picker.camera import load_camera
from picker.paths import data_path, default_scene_path
from picker.poses import camera_down
from picker.sim.scene import load_scene, reach_radius
from picker.sim.world import block_outline, block_pose, make_world, squares_apart
from picker.task.bins import capacity
from picker.task.config import Table
from picker.task.survey import cover_eyes, cover_poses, survey_poses

CROWDED = data_path("sim", "crowded.toml")


@pytest.fixture(scope="module")
def scene():
    return load_scene(CROWDED)


def test_worlds_fill_the_reachable_table(scene) -> None:
    touching = 0
    reach = reach_radius(scene.arm, scene.block_side / 2)
    for seed in range(6):
        w = make_world(scene, seed)
        assert 12 <= len(w.blocks) <= 20
        xy = np.array([b.T_world_block[:2, 3] for b in w.blocks])
        r, bearing = np.hypot(xy[:, 0], xy[:, 1]), np.degrees(np.arctan2(xy[:, 1], xy[:, 0]))
        assert np.all((r >= 0.12) & (r <= 0.29) & (r < reach)) and np.all(np.abs(bearing) <= 75)
        assert all(w.bin_at(p) is None for p in xy)  # no block starts in a bin
        for a, b in itertools.combinations(w.blocks, 2):
            assert squares_apart(block_outline(a), block_outline(b), 0.0)  # never overlap
            d = np.linalg.norm(a.T_world_block[:2, 3] - b.T_world_block[:2, 3])
            touching += d < a.side * math.sqrt(2)  # closer than circles allow
        per_class = {c: sum(b.label == c for b in w.blocks) for c in scene.classes}
        table = Table.from_scene(scene)
        for bin_ in table.bins:
            assert per_class[bin_.label] <= capacity(bin_, scene.block_side)
    assert touching > 0  # packed on outlines, not on circumscribed circles


def test_survey_views_cover_the_block_region(scene) -> None:
    """Every point of the region is inside some view's image (projected through the camera
    at the view's eye), with a block side to spare, and the arm reaches every view."""
    from picker.poses import survey_configuration
    from picker.rigs.sim import load_rig_parts

    table = Table.from_scene(scene)
    cover = table.survey_cover
    assert cover is not None
    camera = load_camera(data_path("calibration", "sim_camera.yaml"))
    eyes = cover_eyes(cover, camera, scene.block_side)
    assert len(eyes) > 3
    rng = np.random.default_rng(0)
    r = rng.uniform(0.12, 0.29, 400)
    b = rng.uniform(*cover.bearing, 400)
    pts = np.column_stack([r * np.cos(b), r * np.sin(b), np.full(400, scene.block_side)])
    seen = np.zeros(400, bool)
    margin = camera.fx * scene.block_side / 2 / (cover.height - scene.block_side)
    for x, y, yaw in eyes:
        T_cw = np.linalg.inv(camera_down(x, y, cover.height, yaw))
        pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
        uv = pc[:, :2] / pc[:, 2:3] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
        inside = (uv[:, 0] > margin) & (uv[:, 0] < camera.width - margin)
        seen |= inside & (uv[:, 1] > margin) & (uv[:, 1] < camera.height - margin)
    assert seen.all(), pts[~seen][:5]
    _, _, model, _ = load_rig_parts(scene, None, None)
    q0 = survey_configuration(model)
    qs = cover_poses(model, camera, cover, scene.block_side, q0)
    assert len(qs) == len(eyes)
    for q, (x, y, _) in zip(qs, eyes, strict=True):
        assert model.within_limits(q)
        p = model.fk(q, "camera")[:3, 3]
        assert abs(p[2] - cover.height) < 0.01 and math.hypot(p[0] - x, p[1] - y) < 0.03


def test_default_table_keeps_its_three_waist_turns() -> None:
    from picker.poses import survey_configuration
    from picker.rigs.sim import load_rig_parts

    s = load_scene(data_path("sim", "default.toml"))
    assert Table.from_scene(s).survey_cover is None
    _, _, model, camera = load_rig_parts(s, None, None)
    q0 = survey_configuration(model)
    qs = survey_poses(model, camera, q0, (0.0, 0.45, -0.45), None, s.block_side)
    assert [round(float(q[0] - q0[0]), 6) for q in qs] == [0.0, 0.45, -0.45]


def test_bench_finds_a_block_set_down_on_another(scene) -> None:
    w = make_world(scene, 1)
    a, b, c = w.blocks[:3]
    for blk, dx in ((a, 0.0), (b, 0.02), (c, -0.04)):  # a and b overlap, c clear of both
        blk.T_world_block = block_pose(dx, 0.17, 0.3, scene.block_side)
        blk.in_bin = "cat bin"
    assert stacked_blocks(w) == {a.id, b.id}
    b.in_bin = "bird bin"  # overlapping outlines in two bins: not the same floor
    assert stacked_blocks(w) == set()


def test_bench_lists_a_block_in_another_class_bin(scene) -> None:
    w = make_world(scene, 1)
    truth = {b.label: b.name for b in scene.bins}
    assert misplaced_blocks(w, truth) == []  # all on the table
    blk = w.blocks[0]
    other = next(b.name for b in scene.bins if b.label != blk.label)
    blk.in_bin = truth[blk.label]
    assert misplaced_blocks(w, truth) == []
    blk.in_bin = other
    (m,) = misplaced_blocks(w, truth)
    assert m["block"] == f"{blk.label} (sim id {blk.id})"
    assert other in m["reason"] and truth[blk.label] in m["reason"]


def test_bench_pick_scene_option_checks_the_file(tmp_path, capsys) -> None:
    from picker.cli import main

    bad = tmp_path / "no.toml"
    assert main(["bench", "pick", "--scene", str(bad), "--trials", "1"]) == 2
    assert str(bad) in capsys.readouterr().err


@pytest.mark.parametrize(("arm", "ok"), [("arm4", True), ("arm5", False)])
def test_a_block_the_camera_cannot_look_down_on_is_infeasible(arm: str, ok: bool) -> None:
    """At 0.28 m arm5 reaches the grasp but not the camera pose above the block where the
    alignment ends: it failed in APPROACH ('cannot reach above the block'), now infeasible
    before anything moves. arm4 reaches both."""
    from picker.rigs.sim import make_rig
    from picker.task.config import TaskConfig
    from picker.task.feasibility import check_block
    from picker.task.motion import Mover

    with make_rig(CROWDED, 1, arm=arm) as rig:
        mover = Mover(rig, TaskConfig())
        xy = np.array([0.255, -0.118])
        f = check_block(
            mover, xy, math.atan2(xy[1], xy[0]), 0.03, np.array([0.0, -0.265]), rig.q_home
        )
    assert f.ok is ok, f.reason
    if not ok:
        assert f.reason.startswith("camera pose above the block out of reach")


class _MissesOneBlock:
    """The ground-truth detector, blind to the block nearest ``xy`` while any other block
    is still on the table (as the shipped detector misses a block among touching ones)."""

    def __init__(self, rig, xy) -> None:
        from picker.rigs.truth_detector import TruthDetector

        self.inner, self.rig, self.xy = TruthDetector(rig.camera), rig, np.asarray(xy)
        self.hidden = min(
            rig.world.blocks, key=lambda b: float(np.linalg.norm(b.T_world_block[:2, 3] - xy))
        )

    def detect(self, frame):
        dets = self.inner.detect(frame)
        others = [b for b in self.rig.world.blocks if b is not self.hidden and b.in_bin is None]
        if not others:
            return dets
        truth = self.rig.camera.last_truth
        hid = [t for t in truth.in_view() if t.id == self.hidden.id]
        if not hid:
            return dets
        x0, y0, x1, y1 = hid[0].box_px
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        return [
            d for d in dets
            if not (d.box_px[0] <= cx <= d.box_px[2] and d.box_px[1] <= cy <= d.box_px[3])
        ]  # fmt: skip


def test_a_block_missed_among_its_neighbours_is_found_by_surveying_again() -> None:
    """[survey] again: once the planned blocks are placed the table is surveyed once more,
    and the block the detector missed while its neighbours stood there is placed."""
    from dataclasses import replace

    from picker.rigs.sim import make_rig
    from picker.sim.scene import load_scene
    from picker.task.config import Table
    from picker.task.launch import make_request
    from picker.task.machine import PickAndPlace

    base = load_scene(default_scene_path())
    scene = replace(base, survey=replace(base.survey, again=1))
    rig = make_rig(scene, 1)
    det = _MissesOneBlock(rig, rig.world.blocks[0].T_world_block[:2, 3])
    table = Table.from_scene(scene)
    assert table.survey_again == 1
    task = PickAndPlace(rig, det, table, make_request(table, None, None, None))
    report = task.run()
    assert report.state == "DONE", report.table()
    assert det.hidden.in_bin is not None  # placed, after the second survey
    bins = {b.label: b.name for b in scene.bins}
    assert all(b.in_bin == bins[b.label] for b in rig.world.blocks), report.table()


def test_bench_counts_a_full_bin_only_when_the_truth_overfills_it(scene) -> None:
    """Arm5, seed 0: 'bird bin is full (6 slots)' on a table of 5 birds (misnamed blocks
    filled it): that block is a failure, not one excused as bound for a full bin."""
    from picker.task.report import BlockReport, RunReport

    table = Table.from_scene(scene)
    bird_bin = next(b for b in table.bins if b.label == "bird")
    cap = capacity(bird_bin, table.block_side)
    w = make_world(scene, 0)
    report = RunReport()
    report.blocks.append(BlockReport("bird-2", "bird", bird_bin.name, (0.2, 0.0), "failed",
                                     reason=f"{bird_bin.name} is full ({cap} slots)"))  # fmt: skip
    birds = [b for b in w.blocks if b.label == "bird"]
    assert len(birds) <= cap and truly_full(report, w, table) == 0
    others = [b for b in w.blocks if b.label != "bird"]
    for b in others[: cap + 1 - len(birds)]:
        b.label = "bird"  # now one more true bird than the bin holds
    assert truly_full(report, w, table) == 1


def test_bench_judges_a_block_never_seen_on_its_true_pose() -> None:
    """A block the survey never saw is infeasible when the task's own check says its true
    pose is out of reach (arm5 cannot look down on a block 0.285 m out), a failure when it
    is in reach; a block the report names (within a block side) is the report's."""
    from picker.bench.pick import unseen_blocks
    from picker.rigs.sim import make_rig
    from picker.task.config import TaskConfig
    from picker.task.motion import Mover
    from picker.task.report import BlockReport, RunReport

    sc = load_scene(CROWDED)
    with make_rig(CROWDED, 5, arm="arm5") as rig:
        w, table = rig.world, Table.from_scene(sc)
        w.blocks[:] = w.blocks[:3]
        polar = [(0.285, -70.0), (0.18, 10.0), (0.2, 40.0)]  # (m, deg)
        for b, (r, bearing) in zip(w.blocks, polar, strict=True):
            a = math.radians(bearing)
            b.T_world_block = block_pose(r * math.cos(a), r * math.sin(a), a, sc.block_side)
        mover = Mover(rig, TaskConfig())
        report = RunReport()
        seen_xy = w.blocks[2].T_world_block[:2, 3] + 0.004  # where the survey saw it
        report.blocks.append(BlockReport("b1", "cat", "cat bin", tuple(seen_xy)))
        n_out, fails = unseen_blocks(mover, rig.q_home, w, report, table)
    assert n_out == 1
    (f,) = fails
    assert f["block"].endswith(f"(sim id {w.blocks[1].id})") and f["reason"].startswith("never")
