"""Boards: rendered chessboard and ChArUco corners against the renderer's truth, the
canonical corner order, partial ChArUco views, the blur measure."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from _calib_helpers import CHARUCO, CHESSBOARD

from picker.calibration.boards import Board, BoardError, detect, edge_width_px, parse_size
from picker.camera import sim_camera
from picker.geometry import inv_T, transform_points
from picker.paths import data_path
from picker.poses import camera_down
from picker.sim.boards import place_board
from picker.sim.render import Lighting, Renderer
from picker.sim.scene import load_scene
from picker.sim.world import make_world


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(sim_camera())


def render_board(renderer: Renderer, board: Board, T_world_camera: np.ndarray, **light):
    world = make_world(load_scene(data_path("sim", "default.toml")), 0)
    prop = place_board(world, board, (0.20, 0.0))
    image, _ = renderer.render(world, T_world_camera, Lighting(**light))
    truth = renderer.camera.project(transform_points(inv_T(T_world_camera), prop.corners_world()))
    return image, truth


@pytest.mark.parametrize("board", [CHESSBOARD, CHARUCO], ids=["chessboard", "charuco"])
def test_detected_corners_match_the_rendered_truth(renderer: Renderer, board: Board) -> None:
    T = camera_down(0.21, 0.01, 0.26, yaw=0.15)
    image, truth = render_board(renderer, board, T, noise_sigma=2.0, seed=3)
    det = detect(board, image)
    assert det is not None
    assert det.ids.size == board.corner_points.shape[0]
    err = det.corners_px - truth[det.ids]
    rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    assert rms < 0.12, rms  # sub-pixel: a calibration to 0.15 px needs this
    assert np.abs(err).max() < 0.4


def test_chessboard_order_is_canonical_whatever_the_camera_yaw(renderer: Renderer) -> None:
    # Turned by 180 deg the grid looks the same to OpenCV, which may start from either end;
    # the colour of the square outside corner 0 fixes the order.
    for yaw in (0.0, np.pi - 0.2, np.pi / 2 - 0.3):
        image, truth = render_board(renderer, CHESSBOARD, camera_down(0.20, 0.0, 0.30, yaw=yaw))
        det = detect(CHESSBOARD, image)
        assert det is not None
        np.testing.assert_allclose(det.corners_px, truth, atol=0.4)


def test_charuco_partial_view_is_detected_by_id(renderer: Renderer) -> None:
    # Camera shifted so part of the board is out of the image: ChArUco still gives corners.
    image, truth = render_board(renderer, CHARUCO, camera_down(0.20, 0.09, 0.22))
    det = detect(CHARUCO, image)
    assert det is not None
    n = CHARUCO.corner_points.shape[0]
    assert 6 <= det.ids.size < n
    np.testing.assert_allclose(det.corners_px, truth[det.ids], atol=0.4)


def test_edge_width_grows_with_blur(renderer: Renderer) -> None:
    image, _ = render_board(renderer, CHESSBOARD, camera_down(0.20, 0.0, 0.26))
    det = detect(CHESSBOARD, image)
    assert det is not None
    sharp = edge_width_px(image, det)
    blurred = edge_width_px(cv2.GaussianBlur(image, (0, 0), 2.0), det)
    assert 1.5 < sharp < 3.0  # a sharp rendering: about 2 px
    assert blurred > 4.0  # the default rejection threshold
    assert blurred > 1.5 * sharp  # the measure follows the blur, not the board


def test_bad_board_descriptions() -> None:
    with pytest.raises(BoardError, match="COLSxROWS"):
        parse_size("nine by six")
    with pytest.raises(BoardError, match="smaller than the square"):
        Board.charuco(7, 5, 0.02, 0.03)
    with pytest.raises(BoardError, match="dictionary"):
        Board.charuco(7, 5, 0.03, 0.02, "DICT_NOPE")
    with pytest.raises(BoardError, match="needs 55 markers"):
        Board.charuco(11, 10, 0.03, 0.02, "DICT_4X4_50")
