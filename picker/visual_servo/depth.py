"""Where the depths Z of the interaction matrix come from.

Three sources, as in seed 004 ("the depth can be approximated or estimated"):

* estimated from the current pose: the block's four fiducials form a square of known side,
  so ``cv2.solvePnP`` with ``SOLVEPNP_IPPE_SQUARE`` gives ``T_camera_square`` and with it the
  depth of every corner (:func:`square_depths`);
* the desired depths Z* (constant, known from the desired pose): :func:`depths_from_pose`
  on the desired pose;
* given: any array the caller has (e.g. a constant guess), passed straight to the law.

Corner order (the project's, ``picker.sim.world.Block.fiducials_block``): in the square's
frame (z out of the top face) the corners are (+h, +h), (-h, +h), (-h, -h), (+h, -h) with
h = side/2. ``SOLVEPNP_IPPE_SQUARE`` requires (-h, +h), (+h, +h), (+h, -h), (-h, -h) instead;
:data:`IPPE_FROM_OURS` maps one to the other, so the returned pose is that of the same
square frame. The *depths* do not depend on where the cycle starts or which way it turns:
every symmetry of a square (turns by 90 deg, flips about an in-plane axis) is a rigid motion,
so any order that goes round the square (e.g. ``picker.fiducials.order_corners``) gives each
corner its true depth; only the returned pose's axes change.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike

from picker.arrays import F64
from picker.geometry import make_T, transform_points

__all__ = [
    "IPPE_FROM_OURS",
    "depths_from_pose",
    "square_depths",
    "square_object_points",
    "square_pose",
]

#: ``IPPE_FROM_OURS[k]`` is the index, in our corner order, of IPPE_SQUARE's k-th corner.
IPPE_FROM_OURS: tuple[int, int, int, int] = (1, 0, 3, 2)

_OUR_CORNERS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def square_object_points(side: float) -> F64:
    """The square's corners (4 x 3) in its own frame, in our corner order [m]."""
    if not side > 0:
        raise ValueError(f"square side must be positive, got {side}")
    return np.column_stack([_OUR_CORNERS * (side / 2), np.zeros(4)])


def square_pose(xy: ArrayLike, side: float) -> F64:
    """Pose ``T_camera_square`` (4x4) of a square of known side from its 4 image corners.

    Args:
        xy: 4 x 2 normalized undistorted corners, in our corner order (module docstring).
            Normalized input lets the caller's own undistortion (``CameraModel.normalize``)
            stand, so OpenCV sees an ideal camera with K = I.
        side: side of the square [m].

    Raises:
        ValueError: not 4 finite corners, or solvePnP fails.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.shape != (4, 2) or not np.all(np.isfinite(xy)):
        raise ValueError(f"square_pose needs 4 x 2 finite corners, got {xy.shape}")
    order = list(IPPE_FROM_OURS)
    ok, rvec, tvec = cv2.solvePnP(
        square_object_points(side)[order],
        xy[order],
        np.eye(3),
        None,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    if not ok:
        raise ValueError("solvePnP (IPPE_SQUARE) found no pose for these corners")
    R, _ = cv2.Rodrigues(rvec)
    return make_T(R, tvec.reshape(3))


def depths_from_pose(T_camera_object: ArrayLike, P_object: ArrayLike) -> F64:
    """Depths Z (N,) [m] of object points (N x 3, object frame) seen from a camera pose."""
    return transform_points(T_camera_object, P_object)[:, 2].copy()


def square_depths(xy: ArrayLike, side: float) -> F64:
    """Depths (4,) [m] of the square's corners, from the pose IPPE_SQUARE estimates.

    Example:
        >>> P = square_object_points(0.02) + [0.0, 0.0, 0.1]  # square 10 cm ahead
        >>> np.round(square_depths(P[:, :2] / P[:, 2:], 0.02), 6)
        array([0.1, 0.1, 0.1, 0.1])
    """
    return depths_from_pose(square_pose(xy, side), square_object_points(side))
