"""The task's GRASP state: from the aligned view to a block verified in the fingers.

On a still table: look closer, plan the pre-grasp pose and the descent, go down, close,
verify (:mod:`picker.task.grasping`). On a moving table the grasp is an interception timed
from the table's motion (:mod:`picker.task.moving`): from the close look (block pose true at
the frame's time ``t_seen``) the closing time is chosen, ``t_close = now + (the moves to the
pre-grasp pose and down, estimated) + margin``; the fingers go down, open, where the block
will be at ``t_close`` (position, and yaw on a turntable), wait there, and start closing
``t_fingers`` before it, the time they take from open to the block's side. An arm that
arrives late re-targets along the table at the grasp height (at most twice). On a turntable
a block turned too far from the jaws is waited for (:func:`jaw_window`): the closing time is
put off until the turn brings it round, the arm hovering at the pre-grasp pose meanwhile.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from picker.errors import UnreachableError
from picker.fiducials import find_squares
from picker.task.feasibility import tool_yaw
from picker.task.grasping import (
    GraspPlan,
    look_closer,
    plan_grasp,
    settle_gripper,
    verify_grasp,
)
from picker.task.locate import wrap_quarter
from picker.task.moving import move_time, predict_tool, solve_on_arrival
from picker.task.states import Event
from picker.task.targeting import choose_near, grasp_pose
from picker.visual_servo.align import AlignError, AlignStep

if TYPE_CHECKING:
    from picker.task.machine import PickAndPlace

E = Event

#: The fingers wait this long over the block's path before it arrives [s]: room for the
#: moves' estimated durations to be short.
INTERCEPT_MARGIN_S = 0.4


def grasp(m: PickAndPlace) -> Event:
    """The GRASP state's handler (module docstring); OK, RETRY or FAILED."""
    b = m._current
    assert b is not None and m._aligned is not None
    side, cfg, arm = m.table.block_side, m.cfg, m.rig.arm
    moving = m.table_clock.moving and m.predict_grasp
    if moving:
        T_seen, t_seen = look_closer_moving(m)
    else:
        T_seen = look_closer(
            m.mover, m.rig.camera_model, m._read, m.fiducials,
            grasp_pose(m.rig.model, m.rig.camera_model, m._aligned.steps[-1], side),
            side, cfg.look_height,
        )  # fmt: skip
        t_seen = m.rig.clock.now()
    arm.set_gripper(m.rig.servo_map.gripper.max_opening)
    try:
        plan, t_close = _plan(m, T_seen, t_seen, moving)
        m.mover.move(plan.q_pre, "pre-grasp")
    except UnreachableError as e:
        m._fail(f"grasp pose out of reach: {e}")
        return E.FAILED
    if plan.jaw_offset > cfg.yaw_tolerance:  # known only now, from the aligned view
        b.outcome = "infeasible"
        deg = math.degrees(plan.jaw_offset)
        b.reason = f"block turned {deg:.0f} deg from the jaws (seen when aligned)"
        m._why = b.reason
        return E.FAILED
    if moving:
        _hover(m, plan, t_close)
    m.mover.follow(plan.descent, "descend to grasp")
    if moving:
        _wait_for_block(m, plan, T_seen, t_seen, t_close)
    arm.set_gripper(max(0.0, side - cfg.squeeze))
    check = verify_grasp(
        settle_gripper(arm, m.rig.clock), side, cfg.grasp_opening_tol, cfg.grasp_min_load
    )
    if check.held:
        m._holding = True
        m._why = check.reason
        return E.OK
    # not verified: open, back up, and (once) align again
    arm.set_gripper(m.rig.servo_map.gripper.max_opening)
    settle_gripper(arm, m.rig.clock)
    T_from, T_to = plan.T_grasp, plan.T_pre
    if moving:  # straight up from where the fingers followed the block to
        T_from = m.rig.model.fk(m._q(), "tool")
        T_to = _above(T_from, plan.T_pre)
    m.mover.follow(m.mover.line(T_from, T_to, m._q()), "back off")
    fails = m._grasp_fails[b.name] = m._grasp_fails.get(b.name, 0) + 1
    if fails <= cfg.grasp_retries:
        m.report.events.append(f"{b.name}: {check.reason}; opened, aligning again")
        m._why = check.reason
        m._camera_above_block()
        return E.RETRY
    m._fail(check.reason)
    return E.FAILED


def _above(T: np.ndarray, T_pre: np.ndarray) -> np.ndarray:
    """``T`` raised to the pre-grasp height (straight up from where the fingers are)."""
    out = T.copy()
    out[2, 3] = T_pre[2, 3]
    return out


def _plan(
    m: PickAndPlace, T_seen: np.ndarray, t_seen: float, moving: bool
) -> tuple[GraspPlan, float]:
    """The grasp plan and when the fingers close on the block (still: now)."""
    side, cfg, clock = m.table.block_side, m.cfg, m.rig.clock
    q = m._q()
    plan = plan_grasp(m.mover, m.rig.model, T_seen, side, cfg.pregrasp_clearance, q)
    if not moving:
        return plan, clock.now()
    motion, sm = m.table_clock.motion, m.rig.servo_map
    for _ in range(2):  # the moves' duration depends on where they go
        qs = [q, plan.q_pre, *plan.descent]
        t_moves = sum(move_time(sm, a, b) for a, b in zip(qs, qs[1:], strict=False))
        t_close = clock.now() + t_moves + INTERCEPT_MARGIN_S
        T = predict_tool(motion, T_seen, t_close - t_seen)
        plan = plan_grasp(m.mover, m.rig.model, T, side, cfg.pregrasp_clearance, q)
    if plan.jaw_offset > cfg.yaw_tolerance and m.table_clock.turns:
        t_ok = jaw_window(m, T_seen, t_seen, t_close, q)
        if t_ok is not None:  # the turntable brings the block round to the jaws then
            t_close = t_ok
            T = predict_tool(motion, T_seen, t_close - t_seen)
            plan = plan_grasp(m.mover, m.rig.model, T, side, cfg.pregrasp_clearance, q)
    return plan, t_close


def jaw_window(
    m: PickAndPlace, T_seen: np.ndarray, t_seen: float, t0: float, q: np.ndarray
) -> float | None:
    """The first time from ``t0`` on (0.2 s steps, up to a quarter turn of the table) at
    which the turning block lies within 3/4 of ``yaw_tolerance`` of the jaws the arm gives
    at its predicted place (a 4-joint arm's waist sets the jaws' yaw); None if never."""
    motion, model, mover = m.table_clock.motion, m.rig.model, m.mover
    assert motion is not None
    tol = 0.75 * m.cfg.yaw_tolerance
    for k in range(int((math.pi / 2) / abs(motion.omega) / 0.2) + 1):
        t = t0 + 0.2 * k
        T = predict_tool(motion, T_seen, t - t_seen)
        try:
            jaw = tool_yaw(model.fk(mover.solve_tool(T, q), "tool"))
        except UnreachableError:
            continue
        if abs(wrap_quarter(math.atan2(T[1, 0], T[0, 0]) - jaw)) <= tol:
            return t
    return None


def _hover(m: PickAndPlace, plan: GraspPlan, t_close: float) -> None:
    """Wait at the pre-grasp pose while the block is still far off (a grasp timed for the
    block's turn): go down only in time to close on it."""
    sm, clock = m.rig.servo_map, m.rig.clock
    qs = [plan.q_pre, *plan.descent]
    t_down = sum(move_time(sm, a, b) for a, b in zip(qs, qs[1:], strict=False))
    wait = t_close - INTERCEPT_MARGIN_S - t_down - clock.now()
    if wait > 0:
        clock.sleep(wait)


def fingers_time(m: PickAndPlace) -> float:
    """How long the fingers take from open to the block's side [s] (the gripper servo at
    its velocity limit over its open-to-closed travel)."""
    g = m.rig.servo_map.gripper
    speed = g.max_velocity * g.max_opening / (abs(g.open_ticks - g.closed_ticks) * g.tick_rad)
    return max(0.0, g.max_opening - m.table.block_side) / speed


def _wait_for_block(
    m: PickAndPlace, plan: GraspPlan, T_seen: np.ndarray, t_seen: float, t_close: float
) -> None:
    """At the grasp pose: wait until the block comes between the fingers; late, follow it
    along the table to where it will be (at most twice)."""
    clock, motion, sm = m.rig.clock, m.table_clock.motion, m.rig.servo_map
    t_f = fingers_time(m)
    for _ in range(2):
        if clock.now() <= t_close - t_f:
            break
        q = m._q()
        T_now = m.rig.model.fk(q, "tool")
        T = predict_tool(motion, T_seen, clock.now() + INTERCEPT_MARGIN_S - t_seen)
        t_move = move_time(sm, q, m.mover.solve_tool(T, q))
        t_close = clock.now() + t_move + INTERCEPT_MARGIN_S
        T = predict_tool(motion, T_seen, t_close - t_seen)
        T[:3, :3] = T_now[:3, :3]  # the jaws as they are: the block turns little meanwhile
        m.mover.move(m.mover.solve_tool(T, q), "follow the block")
    clock.sleep(max(0.0, t_close - t_f - clock.now()))


def look_closer_moving(m: PickAndPlace) -> tuple[np.ndarray, float]:
    """The grasp pose from a close look on a moving table, and the time it was true: the
    camera ``look_height`` above where the block will be on arrival; the aligned view's
    pose and time if the look is out of reach or does not find the block."""
    assert m._aligned is not None
    side, cam, model, tc = m.table.block_side, m.rig.camera_model, m.rig.model, m.table_clock
    step = m._aligned.steps[-1]
    T0, t0 = grasp_pose(model, cam, step, side), step.t
    where = lambda t: tc.at(T0[:2, 3], t0, t)  # noqa: E731
    try:
        q = solve_on_arrival(
            m.mover, m.rig.servo_map, m.rig.clock.now(), where, side + m.cfg.look_height,
            m._q(), True,
        )  # fmt: skip
        m.mover.move(q, "look closer")
    except UnreachableError:
        return T0, t0
    frame = m._read()
    q = m._q()
    squares = find_squares(frame.image, m.fiducials, cam)
    if not squares:
        return T0, t0
    xy = where(frame.t)
    try:
        sq = choose_near(model, cam, q, (float(xy[0]), float(xy[1])), side)(squares)
    except AlignError:
        return T0, t0
    seen = AlignStep(frame.t, sq.corners_px, 0.0, q, np.zeros_like(q))
    return grasp_pose(model, cam, seen, side), frame.t
