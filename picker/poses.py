"""Named poses of the arm, computed from the kinematic model rather than stored as angles,
so that they hold for every arm description."""

from __future__ import annotations

import numpy as np

from picker.errors import UnreachableError
from picker.geometry import inv_T, make_T, rot_z
from picker.kinematics import ArmModel

#: Camera looking straight down, image top towards world +x: optical x = -y_world, y = -x_world.
R_DOWN = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: Where the camera looks from in the survey pose (world frame, m).
SURVEY_EYE = (0.20, 0.0, 0.25)


def camera_down(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """``T_world_camera`` for a camera at (x, y, z) looking straight down, turned by yaw."""
    return make_T(rot_z(yaw) @ R_DOWN, [x, y, z])


def reach_camera_pose(
    arm: ArmModel,
    T_world_camera: np.ndarray,
    T_world_base: np.ndarray | None = None,
    q0: np.ndarray | None = None,
    frame: str = "camera",
    *,
    best_effort: bool = False,
    full: bool | None = None,
) -> np.ndarray:
    """Joint angles that put ``frame`` at a world pose, or the nearest the arm can do.

    The full pose is tried first; an arm without enough joints (no wrist roll) then gets the
    same pose with the rotation about the frame's own z left free. With ``best_effort`` a
    pose that is not exactly reachable even so (a camera mounted slightly askew cannot look
    exactly down from every point) gives the damped-least-squares optimum instead of an
    error, as long as its residual twist is under 0.05 (m and rad). ``full=True`` tries
    only the full pose, ``full=False`` only the one with the free rotation.
    """
    T_base_target = inv_T(T_world_base if T_world_base is not None else np.eye(4)) @ T_world_camera
    if full is not False:
        try:
            return arm.ik(T_base_target, frame, q0, restarts=2)
        except UnreachableError:
            if full:
                raise
    try:
        return arm.ik(T_base_target, frame, q0, mask=(True, True, True, True, True, False))
    except UnreachableError as e:
        if best_effort and e.residual < 0.05:
            return np.asarray(e.q)
        raise


def survey_configuration(arm: ArmModel, T_world_base: np.ndarray | None = None) -> np.ndarray:
    """The survey pose: the camera above the middle of the block area, looking down."""
    return reach_camera_pose(arm, camera_down(*SURVEY_EYE), T_world_base)
