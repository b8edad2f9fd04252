"""The block cycle's lower bound (picker.bench.cycle) against hand-computed profiles and the
simulated arm, and bench pick's per-phase medians."""

from __future__ import annotations

import math

import numpy as np
import pytest

from picker.bench.cycle import (
    MoveLog,
    cycle_bounds,
    gripper_time,
    move_time,
    path_time,
    record_moves,
    trapezoid_time,
)
from picker.bench.pick import cycle_summary, phase_medians
from picker.dynamixel.servo_map import load_servo_map
from picker.paths import data_path
from picker.rigs.sim import make_rig


def test_trapezoid_cruise_and_triangle_by_hand() -> None:
    # 1 rad at v = 2, a = 8: 0.25 s up to speed (0.25 rad), 0.25 s down, 0.5 rad cruising
    assert trapezoid_time(1.0, 2.0, 8.0) == pytest.approx(0.25 + 0.25 + 0.25)
    # 0.125 rad < v^2 / a = 0.5: a triangle, 2 sqrt(d / a) = 0.25 s
    assert trapezoid_time(0.125, 2.0, 8.0) == pytest.approx(0.25)
    # the two branches meet at d = v^2 / a
    assert trapezoid_time(0.5, 2.0, 8.0) == pytest.approx(2 * math.sqrt(0.5 / 8.0))
    assert trapezoid_time(-1.0, 2.0, 8.0) == trapezoid_time(1.0, 2.0, 8.0)
    assert trapezoid_time(0.0, 2.0, 8.0) == 0.0
    with pytest.raises(ValueError, match="positive"):
        trapezoid_time(1.0, 0.0, 8.0)


def test_move_is_its_slowest_joint_and_a_path_stops_at_each_point() -> None:
    v, a = np.array([2.0, 1.0]), np.array([8.0, 8.0])
    # joint 1 is slower (v = 1): 1 rad takes 1 + 1/8 s, joint 0 only 0.75 s
    assert move_time(np.zeros(2), np.array([1.0, 1.0]), v, a) == pytest.approx(1.125)
    one = move_time(np.zeros(2), np.array([0.5, 0.0]), v, a)
    # two stops of 0.5 rad are slower than one move of 1 rad (the stop costs a ramp)
    halves = path_time([np.zeros(2), np.array([0.5, 0.0]), np.array([1.0, 0.0])], v, a)
    assert halves == pytest.approx(2 * one)
    assert halves > move_time(np.zeros(2), np.array([1.0, 0.0]), v, a)


def test_gripper_term_is_its_travel_at_top_speed() -> None:
    sm = load_servo_map(data_path("hardware", "arm4.toml"))
    g = sm.gripper
    span = abs(g.open_ticks - g.closed_ticks) * g.tick_rad  # 512 ticks = 0.785 rad
    speed = g.max_velocity * g.max_opening / span
    assert gripper_time(sm, 0.030) == pytest.approx(2 * (g.max_opening - 0.030) / speed)
    assert gripper_time(sm, 1.0) == 0.0  # a block wider than the opening: no travel


def test_bounds_share_the_moves_of_no_block() -> None:
    sm = load_servo_map(data_path("hardware", "arm4.toml"))
    n = len(sm.joints)
    v = np.array([j.max_velocity for j in sm.joints])
    a = np.array([j.max_acceleration for j in sm.joints])
    z, q1 = np.zeros(n), np.full(n, 0.3)
    log = MoveLog(
        [(None, [z, q1]), ("b1", [q1, z]), ("b2", [z, q1]), ("b2", [q1, z]), (None, [q1, z])]
    )
    t = move_time(z, q1, v, a)
    grip = gripper_time(sm, 0.03)
    b1, b2 = cycle_bounds(log, ["b1", "b2"], sm, 0.03)
    assert b1 == pytest.approx(t + grip + t)  # its move, the gripper, half of the two others
    assert b2 == pytest.approx(2 * t + grip + t)
    assert cycle_bounds(log, [], sm, 0.03) == []


def test_simulated_arm_is_never_faster_than_the_bound() -> None:
    """The sim's move_to follows the servo limits: its time is the bound plus settling."""
    rig = make_rig(None, 0)
    rig.arm.enable()
    key = ["b"]
    log = record_moves(rig.arm, lambda: key[0])
    q0 = rig.arm.read_positions()
    goals = [q0 + np.array([0.8, -0.3, 0.2, 0.1]), q0 + np.array([0.8, -0.28, 0.21, 0.1]), q0]
    t0 = rig.clock.now()
    for q in goals:
        rig.arm.move_to(q, timeout=5.0, tol=0.01)
    took = rig.clock.now() - t0
    assert [k for k, *_ in log.moves] == ["b", "b", "b"]
    np.testing.assert_allclose(log.moves[0][1][0], q0)  # the start is the last reading
    assert all(len(qs) == 2 for _, qs in log.moves)  # three moves, each rest to rest
    sm = rig.servo_map
    v = np.array([j.max_velocity for j in sm.joints])
    a = np.array([j.max_acceleration for j in sm.joints])
    bound = log.times(v, a)["b"]
    # each later move starts where the last arrived (within tol of its goal)
    assert bound == pytest.approx(path_time([q0, *goals], v, a), rel=0.02)
    print(f"sim {took:.3f} s, bound {bound:.3f} s")
    assert bound <= took <= bound + 3 * 0.1  # settling: at most ~0.1 s per move


def test_phase_medians_count_missing_phases_as_zero_in_state_order() -> None:
    phases = [
        {"survey": 1.0, "TRANSPORT": 2.0, "ALIGN": 1.0},
        {"survey": 3.0, "ALIGN": 2.0},
        {"survey": 2.0, "ALIGN": 3.0, "TRANSPORT": 4.0},
    ]
    med = phase_medians(phases)
    assert list(med) == ["survey", "ALIGN", "TRANSPORT"]
    assert med == {"survey": 2.0, "ALIGN": 2.0, "TRANSPORT": 2.0}
    s = cycle_summary([6.0, 8.0, 9.0], phases, [3.0, 2.0, 3.0])
    assert s["cycle_bound_s_median"] == 3.0
    assert s["block_s_over_bound_median"] == 3.0  # ratios 2, 4, 3
    assert cycle_summary([], [], [])["cycle_bound_s_median"] is None
