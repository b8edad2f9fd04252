"""Grasp planning and verification (picker.task.grasping): each sign of a held block on its
own, the descent plan against the arm model, and the shared vertical move."""

from __future__ import annotations

import numpy as np
import pytest

from picker.interfaces import GripperState
from picker.rigs.sim import make_rig
from picker.task.config import TaskConfig
from picker.task.grasping import plan_grasp, still_held, verify_grasp, vertical_to
from picker.task.motion import Mover, tool_down

SIDE, TOL, LOAD = 0.030, 0.003, 0.15


class TestVerifyGrasp:
    """Both signs must agree: the opening at the block's width and the servo pressing."""

    def test_width_and_load_verify(self) -> None:
        assert verify_grasp(GripperState(0.0305, 0.40, 0.018, False), SIDE, TOL, LOAD).held

    def test_right_width_without_load_is_refused(self) -> None:
        """Fingers stopped near the width but pressing on nothing (goal set there)."""
        c = verify_grasp(GripperState(0.0300, 0.02, 0.030, False), SIDE, TOL, LOAD)
        assert not c.held
        assert "load 0.02" in c.reason

    def test_load_at_wrong_width_is_refused(self) -> None:
        """A finger jammed on the block's edge presses, but not at the block's width."""
        c = verify_grasp(GripperState(0.0380, 0.60, 0.018, False), SIDE, TOL, LOAD)
        assert not c.held
        assert "38.0 mm" in c.reason

    @pytest.mark.parametrize("opening", [SIDE - TOL, SIDE + TOL])
    def test_width_bounds_are_inclusive(self, opening: float) -> None:
        assert verify_grasp(GripperState(opening, LOAD, 0.018, False), SIDE, TOL + 1e-12, LOAD).held

    def test_still_held_only_until_the_fingers_close_past_the_block(self) -> None:
        assert still_held(GripperState(SIDE - 0.9 * TOL, 0.0, 0.018, False), SIDE, TOL)
        assert not still_held(GripperState(SIDE - 1.1 * TOL, 0.3, 0.018, False), SIDE, TOL)


@pytest.mark.parametrize("arm", ["arm4", "arm5"])
def test_plan_grasp_descends_straight_to_the_grasp(arm: str) -> None:
    rig = make_rig(None, 1, arm=arm)
    mover = Mover(rig, TaskConfig())
    T_grasp = tool_down(0.20, 0.05, SIDE / 2, np.arctan2(0.05, 0.20))
    plan = plan_grasp(mover, rig.model, T_grasp, SIDE, 0.05, rig.arm.read_positions())
    assert plan.T_pre[2, 3] == pytest.approx(SIDE + 0.05)
    np.testing.assert_allclose(plan.T_pre[:2, 3], plan.T_grasp[:2, 3])
    end = rig.model.fk(plan.descent[-1], "tool")
    np.testing.assert_allclose(end[:3, 3], plan.T_grasp[:3, 3], atol=1e-3)
    # every waypoint on the vertical line through the block
    for q in plan.descent:
        np.testing.assert_allclose(rig.model.fk(q, "tool")[:2, 3], [0.20, 0.05], atol=1e-3)
    assert 0.0 <= plan.jaw_offset <= np.pi / 4


def test_vertical_to_keeps_xy_and_reaches_the_height() -> None:
    rig = make_rig(None, 1, arm="arm5")
    mover = Mover(rig, TaskConfig())
    q = mover.solve_tool(tool_down(0.2, 0.0, 0.05, 0.0), rig.arm.read_positions())
    mover.move(q)
    xy0 = rig.model.fk(rig.arm.read_positions(), "tool")[:2, 3]
    vertical_to(mover, rig.model, 0.09, "lift")
    T = rig.model.fk(rig.arm.read_positions(), "tool")
    assert T[2, 3] == pytest.approx(0.09, abs=3e-3)
    np.testing.assert_allclose(T[:2, 3], xy0, atol=3e-3)
