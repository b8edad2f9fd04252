"""picker.calibration.hand_eye_refine: the mount and the pinhole refined together through the
arm's poses. Against a known synthetic rig: a lens 0.3 % off in focal length moves the
closed-form mount by most of a millimetre; the refinement recovers the focal length and the
mount from the same views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from picker.calibration.boards import BoardDetection
from picker.calibration.hand_eye import board_pose, calibrate_hand_eye, compare_poses
from picker.calibration.hand_eye_refine import project_board, refine_mount_and_lens
from picker.camera import CameraModel
from picker.geometry import make_T

K_TRUE = np.array([[610.0, 0, 318.0], [0, 612.0, 243.0], [0, 0, 1]])
DIST = np.array([0.08, -0.1, 0.0, 0.0, 0.0])
X_TRUE = make_T(cv2.Rodrigues(np.array([[0.03], [-0.05], [0.02]]))[0], [0.012, -0.031, 0.045])
B_TRUE = make_T(np.diag([1.0, -1.0, -1.0]), [0.20, -0.07, 0.0])  # board face up on the table
OBJ = np.array([[0.018 * i, 0.018 * j, 0.0] for j in range(6) for i in range(9)])


def _views(n: int, seed: int) -> list[np.ndarray]:
    """Flange poses looking down on the board from 0.2-0.32 m, tilted up to ~25 deg."""
    rng = np.random.default_rng(seed)
    centre = B_TRUE[:3, 3] + B_TRUE[:3, :3] @ OBJ.mean(axis=0)
    out = []
    while len(out) < n:
        R = cv2.Rodrigues(rng.uniform(-0.45, 0.45, (3, 1)))[0] @ np.diag([1.0, -1.0, -1.0])
        T_cam = make_T(R, centre - R[:, 2] * rng.uniform(0.2, 0.32))
        T_flange = T_cam @ np.linalg.inv(X_TRUE)
        px = project_board(T_flange, X_TRUE, B_TRUE, OBJ, K_TRUE, DIST)
        if (px.min(0) > 5).all() and (px.max(0) < [635, 475]).all():
            out.append(T_flange)
    return out


def _detections(flanges: list[np.ndarray], noise_px: float, seed: int) -> list[BoardDetection]:
    rng = np.random.default_rng(seed)
    dets = []
    for T in flanges:
        px = project_board(T, X_TRUE, B_TRUE, OBJ, K_TRUE, DIST) + rng.normal(0, noise_px, (54, 2))
        dets.append(BoardDetection(px.astype(np.float32), OBJ, np.arange(54), "classic", 0.0))
    return dets


@pytest.fixture(scope="module")
def rig() -> tuple[list[np.ndarray], list[BoardDetection], CameraModel]:
    flanges = _views(14, seed=3)
    K = K_TRUE.copy()
    K[0, 0] *= 1.003  # the lens calibration's error: 0.3 % in focal length
    K[1, 1] *= 1.003
    return flanges, _detections(flanges, 0.05, seed=4), CameraModel(K, DIST, 640, 480)


def test_a_wrong_focal_length_moves_the_closed_form_mount(rig) -> None:
    flanges, dets, cam = rig
    boards = [board_pose(d, cam)[0] for d in dets]
    X = calibrate_hand_eye(flanges, boards, "park").T_flange_camera
    mm, _ = compare_poses(X, X_TRUE)
    assert mm > 0.5  # the reference the refinement is measured against


def test_the_refinement_recovers_focal_length_and_mount(rig) -> None:
    flanges, dets, cam = rig
    boards = [board_pose(d, cam)[0] for d in dets]
    X0 = calibrate_hand_eye(flanges, boards, "park").T_flange_camera
    B0 = flanges[0] @ X0 @ boards[0]
    r = refine_mount_and_lens(flanges, dets, cam, X0, B0)
    assert abs(r.camera.fx / K_TRUE[0, 0] - 1) < 3e-4 and abs(r.camera.fy / K_TRUE[1, 1] - 1) < 3e-4
    mm, deg = compare_poses(r.T_flange_camera, X_TRUE)
    assert mm < 0.2 and deg < 0.05
    assert compare_poses(r.T_base_board, B_TRUE)[0] < 0.3
    assert r.rms_px < 0.08 < r.rms_px_start  # down to the corners' noise (0.05 px per axis)
    assert np.array_equal(r.camera.dist, DIST)


def test_exact_data_is_a_fixed_point() -> None:
    flanges = _views(6, seed=5)
    dets = _detections(flanges, 0.0, seed=6)
    r = refine_mount_and_lens(flanges, dets, CameraModel(K_TRUE, DIST, 640, 480), X_TRUE, B_TRUE)
    assert r.rms_px < 1e-4  # the float32 corners' rounding
    assert np.allclose(r.T_flange_camera, X_TRUE, atol=1e-6)
    assert np.allclose(r.camera.K, K_TRUE, atol=1e-3)
