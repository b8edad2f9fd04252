"""A moving table (the scene's ``[motion]``): the world carries its free blocks with the clock,
a turntable on circles about its centre, a belt along its direction up to its end stop; bad
``[motion]`` fields are one clear error naming the file and the field."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from picker.clock import SimClock
from picker.errors import ConfigError
from picker.paths import data_path
from picker.sim.scene import load_scene
from picker.sim.world import TableDriver, block_outline, make_world, squares_apart

TURNTABLE = data_path("sim", "turntable.toml")
BELT = data_path("sim", "belt.toml")


def _driven(path: Path, seed: int = 3):
    world = make_world(load_scene(path), seed)
    clock = SimClock()
    clock.subscribe(TableDriver(world, clock).advance)
    return world, clock


def test_turntable_turns_blocks_about_its_centre_at_rim_speed_over_radius() -> None:
    world, clock = _driven(TURNTABLE)
    m = world.scene.motion
    assert m is not None and m.kind == "turntable"
    c = np.array(m.centre)
    before = [(b.T_world_block[:2, 3].copy(), b.yaw) for b in world.blocks]
    for _ in range(100):  # 3 s in the steps an alignment sleeps
        clock.sleep(0.03)
    w = m.speed / m.radius  # 0.125 rad/s ccw
    for b, (xy0, yaw0) in zip(world.blocks, before, strict=True):
        r0, r1 = xy0 - c, b.T_world_block[:2, 3] - c
        assert np.linalg.norm(r1) == pytest.approx(np.linalg.norm(r0), abs=1e-9)  # radius kept
        turned = math.atan2(r1[1], r1[0]) - math.atan2(r0[1], r0[0])
        assert math.remainder(turned - w * 3.0, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert math.remainder(b.yaw - yaw0 - w * 3.0, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert b.T_world_block[2, 3] == pytest.approx(b.side)  # still resting on the table


def test_belt_carries_blocks_along_its_direction_by_speed_times_time() -> None:
    world, clock = _driven(BELT)
    before = [b.T_world_block[:3, 3].copy() for b in world.blocks]
    clock.sleep(0.5)
    clock.sleep(0.5)
    for b, p0 in zip(world.blocks, before, strict=True):
        d = b.T_world_block[:3, 3] - p0
        assert d[0] == pytest.approx(0.01 * 1.0, abs=1e-12)  # 1 cm/s along x for 1 s
        assert d[1] == pytest.approx(0.0, abs=1e-12) and d[2] == pytest.approx(0.0, abs=1e-12)


def test_belt_stops_blocks_at_its_end_and_queues_them_without_overlap() -> None:
    scene = replace(load_scene(BELT), block_count=(5, 5))
    world = make_world(scene, 4)
    clock = SimClock()
    clock.subscribe(TableDriver(world, clock).advance)
    for _ in range(60):
        clock.sleep(0.5)  # 30 s: 30 cm, far past the 0.25 m end stop
    xs = [float(b.T_world_block[0, 3]) for b in world.blocks]
    assert max(xs) == pytest.approx(0.25, abs=1e-9)
    assert all(x <= 0.25 + 1e-9 for x in xs)
    out = [block_outline(b) for b in world.blocks]
    for i in range(len(out)):
        for j in range(i + 1, len(out)):
            assert squares_apart(out[i], out[j], -1e-6), (i, j)


def test_held_and_binned_blocks_stay_where_they_are() -> None:
    world, clock = _driven(BELT)
    a, b = world.blocks[0], world.blocks[1]
    a.held, b.in_bin = True, "cat bin"
    pa, pb = a.T_world_block.copy(), b.T_world_block.copy()
    x2 = world.blocks[2].T_world_block[0, 3]
    clock.sleep(2.0)
    assert np.array_equal(a.T_world_block, pa) and np.array_equal(b.T_world_block, pb)
    assert world.blocks[2].T_world_block[0, 3] - x2 == pytest.approx(0.02, abs=1e-12)


def test_the_sim_rig_steps_the_table_with_its_clock() -> None:
    from picker.rigs.sim import make_rig

    with make_rig(BELT, seed=1) as rig:
        x0 = rig.world.blocks[0].T_world_block[0, 3]
        rig.clock.sleep(1.5)
        assert rig.world.blocks[0].T_world_block[0, 3] - x0 == pytest.approx(0.015, abs=1e-12)


def test_a_still_table_has_no_motion() -> None:
    assert load_scene(data_path("sim", "default.toml")).motion is None


def _scene_with(tmp_path: Path, motion: str, base: Path = TURNTABLE) -> Path:
    text = base.read_text().split("[motion]")[0]
    lighting = base.read_text().split("[lighting]", 1)[1]
    p = tmp_path / "moving.toml"
    p.write_text(f"{text}[motion]\n{motion}\n\n[lighting]{lighting}")
    return p


@pytest.mark.parametrize(
    ("motion", "key", "what"),
    [
        (
            'kind = "belt"\nspeed = 0.01\nbearing_deg = 0.0\nradius = 0.1',
            "motion.radius",
            "only for a turntable",
        ),
        (
            'kind = "turntable"\nspeed = 0.01\ncentre = [0.2, 0.0]',
            "motion.radius",
            "a turntable needs radius",
        ),
        ('kind = "carousel"\nspeed = 0.01', "motion.kind", "carousel"),
        ('kind = "belt"\nspeed = -0.01\nbearing_deg = 0.0', "motion.speed", "-0.01"),
        (
            'kind = "turntable"\nspeed = 0.01\ncentre = [0.1, 0.15]\nradius = 0.06',
            "motion.radius",
            "runs under the bin 'cat bin'",
        ),
        (
            'kind = "turntable"\nspeed = 0.01\ncentre = [0.25, 0.0]\nradius = 0.1',
            "motion.radius",
            "beyond the reach",
        ),
        (
            'kind = "belt"\nspeed = 0.01\nbearing_deg = 0.0\nend = 0.4',
            "motion.end",
            "beyond the reach",
        ),
        (
            'kind = "belt"\nspeed = 0.01\nbearing_deg = 0.0\nend = 0.1',
            "motion.end",
            "behind the whole block region",
        ),
        ('kind = "belt"\nspeed = 0.01\nbearing = 0.0', "motion.bearing", "unknown key"),
    ],
)
def test_a_bad_motion_field_is_one_clear_error(
    tmp_path: Path, motion: str, key: str, what: str
) -> None:
    p = _scene_with(tmp_path, motion)
    with pytest.raises(ConfigError) as e:
        load_scene(p)
    msg = str(e.value)
    assert str(p) in msg and key in msg and what in msg, msg


def test_the_hil_rig_steps_the_table_with_its_wall_clock() -> None:
    from picker.clock import WallClock
    from picker.rigs.hil import make_hil_rig

    wall = WallClock()
    t_before = wall.now()
    with make_hil_rig(BELT, seed=1) as rig:
        t_made = wall.now()
        x0 = float(
            load_scene(BELT) and make_world(load_scene(BELT), 1).blocks[0].T_world_block[0, 3]
        )
        wall.sleep(0.4)
        t_read = wall.now()
        rig.camera.read()  # a frame shows the table where it has carried the blocks
        moved = float(rig.world.blocks[0].T_world_block[0, 3]) - x0
        assert 0.01 * (t_read - t_made) <= moved <= 0.01 * (wall.now() - t_before)


def test_the_task_carries_what_it_saw_to_the_time_it_needs_it() -> None:
    """Sightings from frames taken at different times are carried by the known motion to
    one time (a belt: speed x time along it; a turntable: yaw turned too); reported blocks
    are carried from the time they were stamped; a still table changes nothing."""
    from picker.task.locate import Sighting
    from picker.task.moving import TableClock, predict_tool
    from picker.task.report import BlockReport

    belt = TableClock(load_scene(BELT).motion)
    s = [Sighting("cat", 0.9, (0, 0, 1, 1), np.array([0.15, 0.02]), 0.1, True, t=1.0)]
    (now,) = belt.sightings_at(s, 3.0)
    assert now.xy.tolist() == pytest.approx([0.17, 0.02]) and now.t == 3.0
    assert now.yaw == pytest.approx(0.1)  # a belt does not turn it
    b = BlockReport("cat-1", "cat", "cat bin", (0.15, 0.02))
    belt.refresh([b], 3.0)  # stamped at 3 s
    assert belt.xy(b, 5.0).tolist() == pytest.approx([0.17, 0.02])
    belt.refresh([b], 5.0)
    assert b.xy == pytest.approx((0.17, 0.02))
    turn = TableClock(load_scene(TURNTABLE).motion)
    (t1,) = turn.sightings_at(s, 3.0)
    w = 0.01 / 0.085
    assert t1.yaw == pytest.approx(0.1 + 2.0 * w)
    assert turn.sightings_at(s, 3.0, keep_yaw=False)[0].yaw is None  # left to the grasp
    T = predict_tool(turn.motion, np.eye(4), 0.0)
    assert np.array_equal(T, np.eye(4))
    still = TableClock(None)
    assert still.sightings_at(s, 9.0) is s and still.xy(b, 99.0).tolist() == list(b.xy)


def test_bench_pick_moving_needs_a_scene_with_motion(capsys: pytest.CaptureFixture[str]) -> None:
    from picker.cli import main

    code = main(
        ["bench", "pick", "--moving", "0.01", "--scene", str(data_path("sim", "default.toml"))]
    )
    err = capsys.readouterr().err
    assert code == 2 and "default.toml" in err and "[motion]" in err, err
    from picker.sim.scene import at_speed

    assert at_speed(load_scene(TURNTABLE), 0.0).motion is None  # --moving 0: the same tables still
    assert at_speed(load_scene(TURNTABLE), 0.005).motion.speed == 0.005  # type: ignore[union-attr]


def test_a_law_asked_for_is_the_law_on_a_moving_table_too() -> None:
    from picker.task.alignment import task_align_config
    from picker.task.config import Table, TaskConfig
    from picker.task.moving import tracking_config

    table = Table.from_scene(load_scene(BELT))
    for cfg, law in ((TaskConfig(), "kalman"), (TaskConfig(align_law="pi", moving_law=None), "pi")):
        assert tracking_config(task_align_config(table, cfg), cfg).law == law


def test_the_report_says_where_blocks_left_on_a_moving_table_are_at_the_end() -> None:
    """A block not picked (here: not requested) is reported where the belt has carried it
    by the end of the run, where the bench looks for it, not where it was seen."""
    from picker.rigs.sim import make_rig
    from picker.rigs.truth_detector import TruthDetector
    from picker.task.config import Table
    from picker.task.launch import make_request
    from picker.task.machine import PickAndPlace
    from picker.task.report import BlockReport

    scene = replace(load_scene(BELT), block_count=(1, 1))
    with make_rig(scene, seed=2) as rig:
        table = Table.from_scene(scene)
        m = PickAndPlace(
            rig, TruthDetector(rig.camera), table, make_request(table, None, None, None)
        )
        b = rig.world.blocks[0]
        xy0 = tuple(float(v) for v in b.T_world_block[:2, 3])
        r = BlockReport("cat-1", b.label, "cat bin", xy0, outcome="not_requested")
        m.report.blocks.append(r)
        m.table_clock.refresh(m.report.blocks, rig.clock.now())  # seen now
        rig.clock.sleep(3.0)
        m._done()
        assert r.xy == pytest.approx(tuple(b.T_world_block[:2, 3]), abs=1e-9)
        assert r.xy[0] > xy0[0] + 0.02


def test_a_waiting_block_the_survey_missed_is_kept_on_a_moving_table() -> None:
    """A queued block the new survey did not see (carried out of its views) is put back,
    to be picked where the motion says it is; other failures and new blocks stay as they are."""
    from picker.task.moving import NOT_FOUND_AGAIN, out_of_view
    from picker.task.report import BlockReport

    waiting = BlockReport("cat-1", "cat", "cat bin", (0.2, 0.07))
    given_up = BlockReport("fish-1", "fish", "fish bin", (0.2, 0.0), "failed", "grasp failed")
    pending = {id(waiting), id(given_up)}
    waiting.outcome, waiting.reason, waiting.failed_in = "failed", NOT_FOUND_AGAIN, "DETECT"
    assert out_of_view([waiting, given_up], pending) == [waiting]
    assert waiting.outcome is None and waiting.reason == "" and given_up.outcome == "failed"
    new = BlockReport("bird-1", "bird", "bird bin", (0.2, 0.0), "failed", NOT_FOUND_AGAIN)
    assert out_of_view([new], set()) == []
    import picker.task.plan as plan

    assert f'"{NOT_FOUND_AGAIN}"' in Path(plan.__file__).read_text()  # the plan's own words
