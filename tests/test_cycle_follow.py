"""Mover.follow passes its waypoints without stopping, within the servos' limits, and stays
on the Cartesian line; the cycle bound of such a motion (picker.bench.cycle)."""

from __future__ import annotations

import numpy as np
import pytest

from picker.bench.cycle import MoveLog, move_time, path_time, record_moves
from picker.rigs.sim import make_rig
from picker.task.config import TaskConfig
from picker.task.motion import Mover


def _limits(rig) -> tuple[np.ndarray, np.ndarray]:
    sm = rig.servo_map
    return (
        np.array([j.max_velocity for j in sm.joints]),
        np.array([j.max_acceleration for j in sm.joints]),
    )


def test_a_passed_path_is_bounded_by_each_joints_whole_travel() -> None:
    v, a = np.array([2.0]), np.array([8.0])
    qs = [np.zeros(1), np.array([0.5]), np.array([1.0]), np.array([0.75])]
    log = MoveLog([("b", qs)])
    # one motion: 1.25 rad of travel from rest to rest, t = 1.25 / 2 + 2 / 8
    assert log.times(v, a)["b"] == pytest.approx(1.25 / 2 + 0.25)
    assert log.times(v, a)["b"] < path_time(qs, v, a)  # stopping at each costs more


def test_follow_passes_waypoints_no_faster_than_the_limits_and_on_the_line() -> None:
    rig = make_rig(None, 0)
    rig.arm.enable()
    cfg = TaskConfig()
    mover = Mover(rig, cfg)
    q0 = rig.arm.read_positions()
    T0 = rig.model.fk(q0, "tool")
    T1 = T0.copy()
    T1[2, 3] -= 0.06  # 6 cm straight down, as a descent to a grasp
    qs = mover.line(T0, T1, q0)
    tool: list[np.ndarray] = []
    log = record_moves(rig.arm, lambda: "b")
    read = rig.arm.read_positions

    def sample() -> np.ndarray:
        tool.append(rig.model.fk(rig.arm.q_true, "tool")[:3, 3])
        return read()

    rig.arm.read_positions = sample  # type: ignore[method-assign]
    t0 = rig.clock.now()
    q_end = mover.follow(qs, "descend")
    took = rig.clock.now() - t0
    v, a = _limits(rig)
    assert len(log.moves) == 1 and len(log.moves[0][1]) == len(qs) + 1  # one motion
    bound = log.times(v, a)["b"]
    stops = path_time([q0, *qs], v, a)  # the fastest that stops at every waypoint
    print(f"follow {took:.3f} s, passed-path bound {bound:.3f} s, stop-at-each {stops:.3f} s")
    assert bound <= took < stops
    assert np.all(np.abs(q_end - qs[-1]) <= cfg.move_tol)
    assert not rig.arm.is_moving()
    # the tool stays near the line (the servos are not synchronised: a few mm at most)
    p = np.array(tool)
    off = np.linalg.norm(p[:, :2] - T0[:2, 3], axis=1)
    print(f"largest horizontal offset from the line {1000 * off.max():.2f} mm")
    assert off.max() < 0.003
    assert move_time(q0, qs[-1], v, a) <= bound  # the one-move bound is lower still
