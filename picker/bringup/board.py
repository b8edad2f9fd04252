"""The calibration board lying at a known spot on the table, and the arm looking at it.

The camera steps need no hand-held board: the board lies face up at :data:`BOARD_XY`
(world, m; a mark on the table), and the arm moves the camera over it. The rig is opened
from the rig file as written so far (so each step uses what the earlier ones calibrated).
On sim/HIL the board is a prop the step lays in the simulated world. On the real arm the
person lays it (:data:`LAY_BOARD`: its middle 200 mm straight in front of the waist axis,
its long side running left-right) and confirms; its corners are then where the board's
geometry puts them at that spot (:func:`board_corners_world`), in the base frame through
the rig's ``T_world_base``. Before the lens is calibrated the real arm aims with the drawn
lens (:meth:`~picker.bringup.folder.Setup.rig_spec`, ``lens_guess``).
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
from picker.calibration.boards import Board
from picker.calibration.capture import board_in_camera
from picker.geometry import make_T, transform_points
from picker.interfaces import Rig
from picker.kinematics import ArmModel
from picker.poses import R_DOWN, camera_down, reach_camera_pose
from picker.rigs.open import open_rig

__all__ = [
    "BOARD", "BOARD_XY", "LAY_BOARD", "BoardSession", "board_corners_world", "board_session",
    "move", "pose_problem",
]  # fmt: skip

#: The board: a 9 x 6 inner-corner chessboard of 18 mm squares (fits the view at 0.26 m).
BOARD = Board.chessboard(9, 6, 0.018)
#: Where its middle lies on the table (world, m), and the camera's height above it [m].
BOARD_XY = (0.20, 0.0)
EYE_HEIGHT_M = 0.26
#: How far above the table every joint, the camera and the tool must stay [m].
TABLE_CLEARANCE_M = 0.04
#: How long the shafts settle after a move before a frame is taken [s].
SETTLE_S = 0.3
#: What the person is asked to do on the real arm (BOARD, at BOARD_XY: the board's x runs
#: along the world's -y, so its 9 columns of corners run left-right).
LAY_BOARD = (
    "lay the 9x6 chessboard of 18 mm squares (10 x 7 squares, 180 x 126 mm of pattern) flat "
    "and face up on the table, the middle of the pattern 200 mm straight in front of the "
    "waist axis (x 200 mm, y 0 mm from the arm's base), its long side running left-right "
    "(square to the arm's forward direction); keep it there until bring-up ends"
)


@dataclass
class BoardSession:
    """An open rig with the board on its table.

    Attributes:
        predict: ``q -> board corners in the camera frame`` (N x 3, m) by the controller's
            model, to aim the camera.
        q_center: the configuration with the camera straight above the board.
        corners_world: the board's corners on the table (world, m).
        T_world_base: the arm's base in the world [m].
    """

    rig: Rig
    predict: Callable[[np.ndarray], np.ndarray]
    q_center: np.ndarray
    corners_world: np.ndarray
    T_world_base: np.ndarray


def board_corners_world(center_xy: tuple[float, float] = BOARD_XY) -> np.ndarray:
    """The corners of :data:`BOARD` lying face up with its middle at ``center_xy`` (world,
    m; table top z = 0), N x 3 [m]: the board frame turned as a camera looking straight
    down with its image top towards +x sees it (x_board = -y_world, y_board = -x_world)."""
    mid = BOARD.corner_points.mean(axis=0)
    T = make_T(R_DOWN, np.array([center_xy[0], center_xy[1], 0.0]) - R_DOWN @ mid)
    return transform_points(T, BOARD.corner_points)


@contextmanager
def board_session(setup: Setup) -> Iterator[BoardSession]:
    """Open the rig the rig file describes, lay the board, aim at it; closed after.

    On the real arm the person is asked to lay the board (once a run; the rig opens after
    they confirm), and the camera comes from ``setup.open_camera``.
    """
    real = setup.backend == "real"
    if real and not setup.board_laid:
        setup.confirm(LAY_BOARD)
        setup.board_laid = True
    spec = setup.rig_spec(lens_guess=real)
    with open_rig(spec, setup.seed, open_camera=setup.open_camera) as rig:
        if real:
            T_wb: np.ndarray = rig.T_world_base  # type: ignore[attr-defined]
            corners = board_corners_world(BOARD_XY)
        else:
            from picker.sim.boards import place_board

            T_wb = rig.world.T_world_base  # type: ignore[attr-defined]
            corners = place_board(rig.world, BOARD, BOARD_XY).corners_world()  # type: ignore[attr-defined]
        model = rig.model
        eye = camera_down(BOARD_XY[0], BOARD_XY[1], EYE_HEIGHT_M)
        q_c = reach_camera_pose(model, eye, T_wb, rig.q_home, best_effort=True)
        predict = board_in_camera(T_wb, lambda q: model.fk(q, "camera"), corners)
        yield BoardSession(rig, predict, q_c, corners, T_wb)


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
