"""The calibration board lying at a known spot on the table, and the arm looking at it.

The camera steps need no hand-held board: the board lies face up at :data:`BOARD_XY`
(world, m; a mark on the table), and the arm moves the camera over it. The rig is opened
from the rig file as written so far (so each step uses what the earlier ones calibrated).
A pose is moved to only after :func:`pose_problem` finds nothing wrong with it: inside
the joint limits, every joint and the camera and tool at least :data:`TABLE_CLEARANCE_M`
above the table.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from picker.bringup.folder import Setup
from picker.bringup.state import BringupError
from picker.calibration.boards import Board
from picker.calibration.capture import board_in_camera
from picker.interfaces import Rig
from picker.kinematics import ArmModel
from picker.poses import camera_down, reach_camera_pose
from picker.rigs.open import open_rig

__all__ = ["BOARD", "BOARD_XY", "BoardSession", "board_session", "move", "pose_problem"]

#: The board: a 9 x 6 inner-corner chessboard of 18 mm squares (fits the view at 0.26 m).
BOARD = Board.chessboard(9, 6, 0.018)
#: Where its middle lies on the table (world, m), and the camera's height above it [m].
BOARD_XY = (0.20, 0.0)
EYE_HEIGHT_M = 0.26
#: How far above the table every joint, the camera and the tool must stay [m].
TABLE_CLEARANCE_M = 0.04
#: How long the shafts settle after a move before a frame is taken [s].
SETTLE_S = 0.3


@dataclass
class BoardSession:
    """An open rig with the board on its table.

    Attributes:
        predict: ``q -> board corners in the camera frame`` (N x 3, m) by the controller's
            model, to aim the camera.
        q_center: the configuration with the camera straight above the board.
        corners_world: the board's corners on the table (world, m).
    """

    rig: Rig
    predict: Callable[[np.ndarray], np.ndarray]
    q_center: np.ndarray
    corners_world: np.ndarray


@contextmanager
def board_session(setup: Setup) -> Iterator[BoardSession]:
    """Open the rig the rig file describes, lay the board, aim at it; closed after.

    Raises:
        BringupError: the real arm (the board there is laid by the person: not wired yet).
    """
    if setup.backend == "real":
        raise BringupError(
            "the camera steps on the real arm are not wired into bringup yet: use picker "
            "calibrate camera --live and calibrate hand-eye --live, then --from verify"
        )
    from picker.sim.boards import place_board

    with open_rig(setup.rig_spec(), setup.seed) as rig:
        prop = place_board(rig.world, BOARD, BOARD_XY)  # type: ignore[attr-defined]
        T_wb = rig.world.T_world_base  # type: ignore[attr-defined]
        model = rig.model
        eye = camera_down(BOARD_XY[0], BOARD_XY[1], EYE_HEIGHT_M)
        q_c = reach_camera_pose(model, eye, T_wb, rig.q_survey, best_effort=True)  # type: ignore[attr-defined]
        corners = prop.corners_world()
        predict = board_in_camera(T_wb, lambda q: model.fk(q, "camera"), corners)
        yield BoardSession(rig, predict, q_c, corners)


def pose_problem(model: ArmModel, q: np.ndarray, T_world_base: np.ndarray) -> str:
    """Why the arm must not move to ``q`` ("" when it may): a joint limit, or a part of
    the arm below the table clearance."""
    if not model.within_limits(q):
        return "outside the joint limits"
    frames = {**model.joint_poses(q), **model.fk_all(q, ["camera", "tool"])}
    for name, T in frames.items():
        z = float((T_world_base @ T)[2, 3])
        if z < TABLE_CLEARANCE_M:
            return f"{name} {1000 * z:.0f} mm above the table (< {1000 * TABLE_CLEARANCE_M:.0f})"
    return ""


def move(rig: Rig, q: np.ndarray) -> np.ndarray:
    """Move, let the shafts settle, and return the joint readings."""
    rig.arm.move_to(q, timeout=10.0)
    rig.clock.sleep(SETTLE_S)
    return rig.arm.read_positions()
