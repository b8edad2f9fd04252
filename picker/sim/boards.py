"""Calibration boards as world props: a chessboard or ChArUco board lying on the table.

The renderer draws props into its ideal pinhole canvas before resampling through the lens
distortion, so a board's corners go through exactly the same distortion, blur and noise as
everything else. Black areas are rasterised by exact area coverage (the renderer's
:func:`~picker.sim.raster.fill_exact`), so corner positions carry no rasterisation bias.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from picker.calibration.boards import Board
from picker.geometry import make_T, transform_points
from picker.sim.raster import NEAR, fill_aa, fill_exact
from picker.sim.render import Renderer
from picker.sim.world import World

#: Board frame lying face up on the table: x_board = -y_world, y_board = -x_world, z down
#: (a camera looking straight down with its image top towards +x sees the board upright).
R_FACE_UP = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

_WHITE = np.array([232.0, 232.0, 228.0])
_BLACK = np.array([28.0, 28.0, 30.0])
_LIFT = 0.0005  # m: printed on card, just above the table top


@dataclass
class BoardProp:
    """A board in the world.

    Args:
        board: the pattern.
        T_world_board: pose of the board frame (see :mod:`picker.calibration.boards`).
    """

    board: Board
    T_world_board: np.ndarray
    _polys: list[np.ndarray] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self._polys = [np.column_stack([p, np.zeros(len(p))]) for p in self.board.black_polygons()]

    def corners_world(self) -> np.ndarray:
        """Every board corner in the world frame, N x 3 [m]."""
        return transform_points(self.T_world_board, self.board.corner_points)

    def draw_ideal(
        self, renderer: Renderer, canvas: np.ndarray, T_camera_world: np.ndarray
    ) -> None:
        T_cb = T_camera_world @ self.T_world_board
        x0, y0, x1, y1 = self.board.extent()
        outline = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
        out_c = transform_points(T_cb, outline)
        if np.any(out_c[:, 2] < NEAR):
            return  # the board reaches behind the camera: not drawn (never the case in use)
        fill_aa(canvas, renderer.ideal_px(out_c), tuple(float(v) for v in _WHITE))
        h, w = canvas.shape[:2]
        for poly in self._polys:
            p = renderer.ideal_px(transform_points(T_cb, poly))
            lo, hi = p.min(axis=0), p.max(axis=0)
            if hi[0] < 0 or hi[1] < 0 or lo[0] >= w or lo[1] >= h:
                continue
            fill_exact(canvas, p, _BLACK)


def place_board(
    world: World,
    board: Board,
    center_xy: tuple[float, float] = (0.20, 0.0),
    yaw: float = 0.0,
    clear_blocks: bool = True,
) -> BoardProp:
    """Lay a board face up on the table, centred on ``center_xy`` (world, m), and add it to
    ``world.props``.

    Args:
        world: the world to add it to.
        board: the pattern.
        center_xy: where the middle of the pattern lies.
        yaw: turn about the vertical [rad].
        clear_blocks: remove the blocks (they would hide parts of the board).
    """
    from picker.geometry import rot_z

    R = rot_z(yaw) @ R_FACE_UP
    mid = board.corner_points.mean(axis=0)
    t = np.array([center_xy[0], center_xy[1], _LIFT]) - R @ mid
    prop = BoardProp(board, make_T(R, t))
    if clear_blocks:
        world.blocks.clear()
    world.props.append(prop)
    return prop
