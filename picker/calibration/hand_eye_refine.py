"""The camera mount and the lens refined together, from arm poses over a board that stays put.

``AX = XB`` (:func:`picker.calibration.hand_eye.calibrate_hand_eye`) takes each view's board
pose as given, but a board pose from a lens whose focal length is off by ``e`` puts the
board ``e`` too far or too near, and the mount takes up the difference: in bring-up on
random truths the mount error followed the focal error (0.03 % -> 0.25 mm, 0.25 % -> 1.3 mm,
0.28 % -> 1.8 mm). A lone camera cannot tell focal length from distance in a near
fronto-parallel view; an arm can, since it moves the camera by known amounts. So the
mount ``X = T_flange_camera``, the board's pose in the base ``B`` and the pinhole
``fx, fy, cx, cy`` are refined together to minimise the reprojection of every corner
through the chain

    u_ij = project(K, dist, (T_base_flange_i X)^-1 B p_j)

by Levenberg-Marquardt (distortion is kept: the lens calibration's straight lines fix it
well). The closed-form mount and the calibrated lens are the start.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from picker.calibration.boards import BoardDetection
from picker.camera import CameraModel
from picker.geometry import inv_T, make_T

__all__ = ["RefinedMount", "project_board", "refine_mount_and_lens"]

# parameter steps of the numerical Jacobian: rad and m (mount, board), px (pinhole)
_EPS = np.r_[np.full(12, 1e-6), np.full(4, 1e-3)]


@dataclass
class RefinedMount:
    """The refinement's result.

    Attributes:
        camera: the lens with the refined ``fx, fy, cx, cy`` (distortion as given).
        T_flange_camera: the mount (4x4, m).
        T_base_board: the board in the arm's base (4x4, m).
        rms_px: RMS reprojection error of every corner after; ``rms_px_start`` before.
        iterations: Levenberg-Marquardt iterations taken.
    """

    camera: CameraModel
    T_flange_camera: np.ndarray
    T_base_board: np.ndarray
    rms_px: float
    rms_px_start: float
    iterations: int


def project_board(
    T_base_flange: np.ndarray,
    X: np.ndarray,
    T_base_board: np.ndarray,
    object_points: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
) -> np.ndarray:
    """Pixels (N x 2) of the board's points seen through flange pose, mount and lens.

    Example:
        >>> K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
        >>> B = make_T(np.eye(3), [0.0, 0.0, 0.5])
        >>> project_board(np.eye(4), np.eye(4), B, np.zeros((1, 3)), K, np.zeros(5))
        array([[320., 240.]])
    """
    T_cb = inv_T(T_base_flange @ X) @ T_base_board
    rvec = cv2.Rodrigues(np.ascontiguousarray(T_cb[:3, :3]))[0]
    pts, _ = cv2.projectPoints(object_points.astype(np.float64), rvec, T_cb[:3, 3], K, dist)
    return pts.reshape(-1, 2)


def _delta(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``T`` moved by ``d`` = (rotation vector, translation) in its own frame."""
    return T @ make_T(cv2.Rodrigues(d[:3].reshape(3, 1))[0], d[3:6])


def _unpack(p: np.ndarray, X0, B0, K0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    K = K0.copy()
    K[0, 0] += p[12]
    K[1, 1] += p[13]
    K[0, 2] += p[14]
    K[1, 2] += p[15]
    return _delta(X0, p[0:6]), _delta(B0, p[6:12]), K


def refine_mount_and_lens(
    T_base_flange: Sequence[np.ndarray],
    detections: Sequence[BoardDetection],
    camera: CameraModel,
    X0: np.ndarray,
    T_base_board0: np.ndarray,
    max_iterations: int = 30,
) -> RefinedMount:
    """Refine mount, board pose and pinhole together (see the module's equation).

    Args:
        T_base_flange: the flange pose of each view (4x4, m), from the arm's joint read-back.
        detections: the board's corners in each view (same order).
        camera: the calibrated lens (its ``fx, fy, cx, cy`` are the start; ``dist`` kept).
        X0: the closed-form mount ``T_flange_camera``.
        T_base_board0: the board in the base, e.g. the mean of ``T_base_flange X T_cam_board``.

    Returns:
        The refined lens, mount and board pose; the start's values when no step lowered the
        error.
    """
    dist = camera.dist
    views = list(zip(T_base_flange, detections, strict=True))
    observed = np.concatenate([d.corners_px.reshape(-1, 2) for _, d in views]).ravel()

    def residual(p: np.ndarray) -> np.ndarray:
        X, B, K = _unpack(p, X0, T_base_board0, camera.K)
        proj = [project_board(Tf, X, B, d.object_points, K, dist) for Tf, d in views]
        return np.concatenate(proj).ravel() - observed

    p = np.zeros(16)
    r = residual(p)
    cost, start, mu, it = float(r @ r), float(r @ r), 1e-3, 0
    while it < max_iterations:
        it += 1
        J = np.empty((r.size, p.size))
        for k in range(p.size):
            dp = np.zeros_like(p)
            dp[k] = _EPS[k]
            J[:, k] = (residual(p + dp) - residual(p - dp)) / (2 * _EPS[k])
        H, g = J.T @ J, J.T @ r
        improved = False
        while mu < 1e8:
            step = np.linalg.solve(H + mu * np.diag(np.diag(H) + 1e-12), -g)
            r_new = residual(p + step)
            c_new = float(r_new @ r_new)
            if c_new < cost:
                improved = (cost - c_new) > 1e-12 * cost
                p, r, cost, mu = p + step, r_new, c_new, max(mu / 3, 1e-9)
                break
            mu *= 4
        if not improved:
            break
    X, B, K = _unpack(p, X0, T_base_board0, camera.K)
    n = observed.size // 2
    return RefinedMount(
        CameraModel(K, dist, camera.width, camera.height),
        X,
        B,
        float(np.sqrt(cost / n)),
        float(np.sqrt(start / n)),
        it,
    )
