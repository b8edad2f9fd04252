"""SE(3) helpers on plain numpy arrays.

Poses are 4x4 homogeneous matrices. ``T_a_b`` is the pose of frame b expressed in frame a:
it maps points from b to a, ``p_a = T_a_b @ p_b``. Twists are 6-vectors (v, w), linear first.
Points are rows (N x 3).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from picker.arrays import F64


def make_T(R: ArrayLike, t: ArrayLike) -> F64:
    """Homogeneous transform from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def inv_T(T: ArrayLike) -> F64:
    """Inverse of a rigid transform, without a general matrix inverse."""
    T = np.asarray(T, dtype=float)
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def transform_points(T_a_b: ArrayLike, P_b: ArrayLike) -> F64:
    """Map points (N x 3) from frame b to frame a."""
    T = np.asarray(T_a_b, dtype=float)
    P = np.atleast_2d(np.asarray(P_b, dtype=float))
    return P @ T[:3, :3].T + T[:3, 3]


def rot_x(a: float) -> F64:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> F64:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> F64:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def exp_twist(xi: ArrayLike) -> F64:
    """Exact SE(3) exponential of a twist (v, w) integrated over unit time."""
    return pin.exp6(pin.Motion(np.asarray(xi, dtype=float).reshape(6))).homogeneous


def log_T(T: ArrayLike) -> F64:
    """Twist (v, w) whose exponential is T."""
    return pin.log6(pin.SE3(np.asarray(T, dtype=float))).vector.copy()


def theta_u(R: ArrayLike) -> F64:
    """Rotation vector (axis times angle) of a rotation matrix."""
    return pin.log3(np.asarray(R, dtype=float)).copy()


def skew(w: ArrayLike) -> F64:
    x, y, z = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def twist_transform(T_a_b: ArrayLike) -> F64:
    """6x6 adjoint ``aV_b`` mapping a twist expressed in b to the same motion expressed in a."""
    T = np.asarray(T_a_b, dtype=float)
    R, t = T[:3, :3], T[:3, 3]
    V = np.zeros((6, 6))
    V[:3, :3] = R
    V[:3, 3:] = skew(t) @ R
    V[3:, 3:] = R
    return V


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> F64:
    """``T_world_camera`` for an optical camera (z forward, x right, y down) at ``eye``."""
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking along up: pick any perpendicular
        x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.column_stack([x, y, z]), eye)
