"""SE(3) helpers."""

from __future__ import annotations

import numpy as np

from picker.geometry import (
    exp_twist,
    inv_T,
    log_T,
    look_at,
    make_T,
    rot_x,
    rot_z,
    transform_points,
    twist_transform,
)


def test_inverse_and_points() -> None:
    T = make_T(rot_z(0.3) @ rot_x(-1.1), [0.1, -0.2, 0.3])
    np.testing.assert_allclose(inv_T(T) @ T, np.eye(4), atol=1e-12)
    P = np.array([[0.0, 0, 0], [1, 2, 3]])
    np.testing.assert_allclose(transform_points(inv_T(T), transform_points(T, P)), P, atol=1e-12)


def test_exp_log_round_trip() -> None:
    xi = np.array([0.1, -0.3, 0.2, 0.4, -0.1, 0.25])
    np.testing.assert_allclose(log_T(exp_twist(xi)), xi, atol=1e-12)


def test_twist_transform_is_adjoint() -> None:
    T = make_T(rot_z(0.7), [0.3, 0.1, -0.2])
    xi = np.array([0.01, 0.02, -0.03, 0.004, -0.002, 0.003])
    # T exp(xi) T^-1 = exp(Ad_T xi)
    lhs = T @ exp_twist(xi) @ inv_T(T)
    np.testing.assert_allclose(lhs, exp_twist(twist_transform(T) @ xi), atol=1e-12)


def test_look_at_optical_axes() -> None:
    T = look_at([0.0, 0, 1], [0.0, 0, 0], up=[1.0, 0, 0])
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)  # z forward
    np.testing.assert_allclose(np.linalg.det(T[:3, :3]), 1.0)


def test_no_dead_rpy_to_R() -> None:
    """rpy_to_R had no caller (URDF rotations come from pinocchio): removed, and nothing in
    the package names it."""
    from pathlib import Path

    import picker.geometry

    assert not hasattr(picker.geometry, "rpy_to_R")
    root = Path(picker.geometry.__file__).parent
    assert not [p for p in root.rglob("*.py") if "rpy_to_R" in p.read_text()]
