"""PBVS on the fiducial square: the task ``e = (c*t_c, theta u)`` from two square poses."""

from __future__ import annotations

import numpy as np

from picker.geometry import theta_u
from picker.visual_servo.depth import square_pose


def pbvs_error(
    xy: np.ndarray, desired_xy: np.ndarray, side: float
) -> tuple[np.ndarray, np.ndarray]:
    """PBVS task ``e = (c*t_c, theta u)`` and its interaction ``L = [[c*R_c, 0], [0, I]]``.

    Both poses of the square come from its four corners (IPPE), the current one from ``xy``
    and the desired one from ``desired_xy`` (4 x 2 normalized); ``T_c*_c = T_c*_sq T_sq_c``.
    ``L_w`` is taken as I (exact at the goal, where ``theta u`` vanishes). With this pair,
    ``joint_ibvs(L, e, ...)`` is joint-space PBVS: ``q_dot = -lambda (L eJe)^+ e``, whose
    camera-space form is :func:`picker.visual_servo.laws.pbvs_twist`.

    Args:
        xy: 4 x 2 current corners, normalized (undistorted).
        desired_xy: 4 x 2 desired corners, normalized, same corner order.
        side: side of the square [m].

    Returns:
        (6,) error [m, rad] and 6 x 6 interaction matrix.

    Example:
        >>> sq = np.array([[0.05, -0.05], [-0.05, -0.05], [-0.05, 0.05], [0.05, 0.05]])
        >>> e, L = pbvs_error(sq, sq, 0.021)
        >>> bool(np.allclose(e, 0, atol=1e-9)), L.shape
        (True, (6, 6))
    """
    T = square_pose(desired_xy, side) @ np.linalg.inv(square_pose(xy, side))
    R, t = T[:3, :3], T[:3, 3]
    L = np.eye(6)
    L[:3, :3] = R
    return np.concatenate([t, theta_u(R)]), L
