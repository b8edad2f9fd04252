"""Grasp planning and verification: from the aligned view to a block held in the fingers.

The task's GRASP state is three steps, each here as its own function:

1. :func:`plan_grasp`: the pre-grasp pose ``pregrasp_clearance`` above the block's top, the
   jaw yaw a quarter turn may need, and the straight Cartesian descent to the grasp pose;
   refused (:class:`GraspPlan.jaw_offset` too large) when the block is turned too far from
   the jaws the arm can give (known only from the aligned view).
2. close the fingers ``squeeze`` inside the block's side, and wait for the gripper to settle
   (:func:`settle_gripper`).
3. :func:`verify_grasp`: a held block is proven by two independent signs, the fingers
   stopped at the block's width *and* the servo pressing on it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from picker.camera import CameraModel
from picker.errors import UnreachableError
from picker.fiducials import FiducialConfig, find_squares
from picker.interfaces import Arm, Clock, Frame, GripperState
from picker.kinematics import ArmModel
from picker.task.feasibility import tool_yaw
from picker.task.locate import wrap_quarter
from picker.task.motion import Mover
from picker.task.targeting import choose_near, grasp_pose
from picker.visual_servo.align import AlignError, AlignStep


@dataclass(frozen=True)
class GraspCheck:
    """Whether the fingers hold the block, and why (for the log and the report)."""

    held: bool
    reason: str


def verify_grasp(s: GripperState, side: float, opening_tol: float, min_load: float) -> GraspCheck:
    """A grasp is verified when ``|opening - side| <= opening_tol`` and ``load >= min_load``.

    Either sign alone can lie: fingers closed on nothing still stop near the block's width
    if the goal was set there, and a finger jammed on the block's edge presses without
    holding it square. Both must agree.

    Args:
        s: the gripper's measured state after closing and settling.
        side: the block's side [m] (the opening a held block leaves).
        opening_tol: allowed ``|opening - side|`` [m].
        min_load: least load (fraction of the servo's maximum torque) of a squeeze.

    Example:
        >>> verify_grasp(GripperState(0.0301, 0.4, 0.018, False), 0.030, 0.003, 0.15).held
        True
        >>> verify_grasp(GripperState(0.0185, 0.0, 0.018, False), 0.030, 0.003, 0.15).reason
        'grasp not verified (fingers at 18.5 mm, load 0.00)'
    """
    ok = abs(s.opening - side) <= opening_tol and s.load >= min_load
    what = f"fingers at {s.opening * 1000:.1f} mm, load {s.load:.2f}"
    return GraspCheck(ok, what if ok else f"grasp not verified ({what})")


def settle_gripper(arm: Arm, clock: Clock, timeout: float = 3.0) -> GripperState:
    """Wait until the gripper stops moving (at most ``timeout`` [s]), then a 50 ms pause.

    Returns the gripper's state after the pause.
    """
    t0 = clock.now()
    while arm.read_gripper().moving and clock.now() - t0 < timeout:
        clock.sleep(0.02)
    clock.sleep(0.05)
    return arm.read_gripper()


@dataclass(frozen=True)
class GraspPlan:
    """The moves of one grasp, planned before the arm descends.

    Attributes:
        T_pre: tool pose above the block (turned by the quarter turn the arm needs).
        T_grasp: tool pose at the grasp, same orientation as ``T_pre``.
        q_pre: joint angles at ``T_pre`` [rad].
        descent: joint waypoints of the straight line from ``T_pre`` to ``T_grasp``.
        jaw_offset: the block's yaw relative to the jaws at the grasp, modulo 90 deg [rad].
    """

    T_pre: np.ndarray
    T_grasp: np.ndarray
    q_pre: np.ndarray
    descent: list[np.ndarray]
    jaw_offset: float


def look_closer(
    mover: Mover,
    camera: CameraModel,
    read: Callable[[], Frame],
    fiducials: FiducialConfig,
    T_grasp: np.ndarray,
    side: float,
    height: float,
) -> np.ndarray:
    """The grasp pose again, seen from the camera ``height`` [m] above the block's top.

    A camera-mount error of angle a moves the block's estimate by about ``a * h`` (h the
    camera's height above it): from 0.10 m instead of the 0.20-0.24 m of s*, the error
    that reaches the fingers is 2-2.4 times smaller. Keeps ``T_grasp`` if the pose is out of
    reach or the block's square is not found near where it should be.

    Args:
        mover: moves the arm (its ``model`` is the controller's belief).
        camera: the controller's camera model.
        read: returns a fresh camera frame.
        fiducials: the fiducial extraction settings.
        T_grasp: ``T_base_tool`` at the grasp, from the aligned view.
        side: block side [m].
        height: camera above the block's top face [m].
    """
    model, arm = mover.model, mover.rig.arm
    xy = (float(T_grasp[0, 3]), float(T_grasp[1, 3]))
    try:
        q = mover.solve_camera_above(np.array(xy), side + height, arm.read_positions())
        mover.move(q, "look closer")
    except UnreachableError:
        return T_grasp
    frame = read()
    q = arm.read_positions()
    squares = find_squares(frame.image, fiducials, camera)
    if not squares:
        return T_grasp
    try:
        sq = choose_near(model, camera, q, xy, side)(squares)
    except AlignError:
        return T_grasp
    step = AlignStep(mover.rig.clock.now(), sq.corners_px, 0.0, q, np.zeros_like(q))
    return grasp_pose(model, camera, step, side)


def plan_grasp(
    mover: Mover, model: ArmModel, T_grasp: np.ndarray, side: float, clearance: float, q0
) -> GraspPlan:
    """Plan the pre-grasp pose ``clearance`` [m] above the block's top and the descent.

    Args:
        mover: checks and solves the moves.
        model: the controller's arm model.
        T_grasp: ``T_base_tool`` at the grasp (from the aligned view).
        side: block side [m].
        clearance: tool above the block's top face at the pre-grasp pose [m].
        q0: joint angles now [rad], the IK's start.

    Raises:
        UnreachableError: the pre-grasp pose or the descent is out of reach.
    """
    T_grasp = np.array(T_grasp, float)
    T_pre = T_grasp.copy()
    T_pre[2, 3] = side + clearance
    T_pre, q_pre = mover.quarter_pose(T_pre, q0)
    T_grasp[:3, :3] = T_pre[:3, :3]
    descent = mover.line(T_pre, T_grasp, q_pre)
    jaw = tool_yaw(model.fk(descent[-1], "tool"))
    block_yaw = math.atan2(T_grasp[1, 0], T_grasp[0, 0])
    return GraspPlan(T_pre, T_grasp, q_pre, descent, abs(wrap_quarter(block_yaw - jaw)))


def vertical_to(mover: Mover, model: ArmModel, height: float, what: str) -> np.ndarray:
    """Straight up (or down) to the tool ``height`` [m] above the table, orientation kept.

    Used to lift a grasped block and to retreat from a released one.
    """
    q = mover.rig.arm.read_positions()
    T = model.fk(q, "tool")
    T_up = T.copy()
    T_up[2, 3] = height
    return mover.follow(mover.line(T, T_up, q), what)


def still_held(s: GripperState, side: float, opening_tol: float) -> bool:
    """A block is still in the fingers when they have not closed past it.

    Example:
        >>> still_held(GripperState(0.0295, 0.3, 0.018, False), 0.030, 0.003)
        True
    """
    return s.opening >= side - opening_tol
