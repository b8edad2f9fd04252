"""The task on a moving table: a block carried by the belt at 1 cm/s is aligned on (a tracking
law) and grasped by interception (the fingers close where the block will be); the same grasp
without the prediction, where the block was last seen, closes on nothing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from picker.paths import data_path
from picker.rigs.sim import make_rig
from picker.rigs.truth_detector import TruthDetector
from picker.sim.scene import load_scene
from picker.sim.world import block_pose
from picker.task.config import Table, TaskConfig
from picker.task.launch import make_request
from picker.task.machine import PickAndPlace
from picker.task.moving import TableClock
from picker.task.states import Event
from picker.visual_servo.law_kalman import KalmanLaw


def _aligned_on_a_belt() -> PickAndPlace:
    """One block on sim/belt.toml (1 cm/s along x, 11 s from its end stop), the task run
    from INIT to aligned on it (one survey view)."""
    scene = replace(load_scene(data_path("sim", "belt.toml")), block_count=(1, 1))
    rig = make_rig(scene, seed=2, randomize_lighting=False)
    b = rig.world.blocks[0]
    b.T_world_block = block_pose(0.14, 0.0, 0.0, b.side)
    table = Table.from_scene(scene)
    m = PickAndPlace(
        rig, TruthDetector(rig.camera), table, make_request(table, None, None, None),
        TaskConfig(survey_yaws=(0.0,)),
    )  # fmt: skip
    for handler in (m._init, m._home, m._survey, m._detect, m._select, m._approach):
        assert handler() in (Event.OK, Event.NEXT, Event.SURVEYED), m._why
    assert m._align() is Event.OK, m._why
    return m


def test_a_block_on_a_belt_is_missed_without_the_prediction_and_caught_with_it() -> None:
    """Timed as on a still table (where the block was last seen) the fingers close on
    nothing; aligned again and grasped by interception, they hold it while it still moves."""
    m = _aligned_on_a_belt()
    rig, b = m.rig, m.rig.world.blocks[0]
    with rig:
        m.predict_grasp = False
        assert m._grasp() is Event.RETRY, m._why  # opened, backed off, above it again
        assert rig.arm.held_block is None and "not verified" in m._why
        m.predict_grasp = True
        assert m._align() is Event.OK, m._why
        x_aligned = float(b.T_world_block[0, 3])
        assert m._grasp() is Event.OK, m._why
        assert rig.arm.held_block is b
        assert x_aligned < 0.25 - 0.01  # it was still moving: not caught at the end stop


def test_the_alignment_on_a_moving_table_runs_the_tracking_law() -> None:
    """The task's aligner on a moving table drives a KalmanLaw with the table's process
    noise, and a still table keeps the task's IBVS."""
    from picker.task.alignment import task_align_config
    from picker.task.moving import TABLE_KALMAN_ACCEL, tracking_config

    table = Table.from_scene(load_scene(data_path("sim", "belt.toml")))
    cfg = TaskConfig()
    acfg = tracking_config(task_align_config(table, cfg), cfg)
    assert acfg.law == "kalman" and acfg.fine_enter_px < 0
    assert task_align_config(table, cfg).law == "ibvs"
    assert TABLE_KALMAN_ACCEL < 0.01
    assert TableClock(None).at(np.array([0.2, 0.0]), 0.0, 5.0).tolist() == [0.2, 0.0]
    assert KalmanLaw.name == "kalman"
