"""Point features, interaction matrices (vs finite differences of the projection), the
interaction choices and the depth sources (IPPE_SQUARE pose vs ground truth)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import picker.visual_servo.depth
import picker.visual_servo.features
import picker.visual_servo.interaction
from picker.camera import CameraModel, sim_camera
from picker.geometry import exp_twist, inv_T, make_T, rot_x, rot_y, rot_z, transform_points
from picker.visual_servo.depth import (
    IPPE_FROM_OURS,
    depths_from_pose,
    square_depths,
    square_object_points,
    square_pose,
)
from picker.visual_servo.features import PointFeatures, feature_error, stack, unstack
from picker.visual_servo.interaction import estimate_interaction, interaction_matrix


def _features(T_world_camera: np.ndarray, P_world: np.ndarray) -> np.ndarray:
    P_c = transform_points(inv_T(T_world_camera), P_world)
    return stack(P_c[:, :2] / P_c[:, 2:])


# ---------------------------------------------------------------------------------------------
# smoke


@pytest.mark.parametrize(
    "module",
    [picker.visual_servo.features, picker.visual_servo.interaction, picker.visual_servo.depth],
)
def test_docstring_examples(module) -> None:
    result = doctest.testmod(module, extraglobs={"CameraModel": CameraModel, "np": np})
    assert result.attempted > 0 and result.failed == 0


def test_stack_order_and_error() -> None:
    xy = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert stack(xy).tolist() == [1.0, 2.0, 3.0, 4.0]
    assert np.array_equal(unstack(stack(xy)), xy)
    assert feature_error([1.0, 2.0], [0.5, 3.0]).tolist() == [0.5, -1.0]
    with pytest.raises(ValueError, match="s has 2 features but s\\* has 4"):
        feature_error([1.0, 2.0], [0, 0, 0, 0])


# ---------------------------------------------------------------------------------------------
# correctness vs reference


def test_interaction_matrix_formula() -> None:
    x, y, Z = 0.3, -0.2, 1.5
    L = interaction_matrix([[x, y]], [Z])
    expected = [
        [-1 / Z, 0, x / Z, x * y, -(1 + x * x), y],
        [0, -1 / Z, y / Z, 1 + y * y, -x * y, -x],
    ]
    np.testing.assert_allclose(L, expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_interaction_matrix_matches_finite_differences(seed: int) -> None:
    """Move the camera by exp(eps e_k) (camera frame), reproject: d s / d eps = L e_k."""
    rng = np.random.default_rng(seed)
    T = make_T(rot_z(rng.uniform(-3, 3)) @ rot_x(rng.uniform(-0.5, 0.5)), rng.uniform(-0.2, 0.2, 3))
    P_c = np.column_stack([rng.uniform(-0.3, 0.3, (5, 2)), rng.uniform(0.4, 1.5, 5)])
    P_w = transform_points(T, P_c)
    L = interaction_matrix(P_c[:, :2] / P_c[:, 2:], P_c[:, 2])
    eps = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        fd = (_features(T @ exp_twist(d), P_w) - _features(T @ exp_twist(-d), P_w)) / (2 * eps)
        np.testing.assert_allclose(fd, L[:, k], rtol=0, atol=1e-7, err_msg=f"column {k}")


def test_interaction_choices() -> None:
    xy = np.array([[0.1, 0.2], [-0.1, 0.15], [-0.12, -0.1], [0.08, -0.11]])
    xy_star = np.array([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]])
    Z, Z_star = np.array([0.5, 0.55, 0.6, 0.52]), np.full(4, 0.4)
    L, L_star = interaction_matrix(xy, Z), interaction_matrix(xy_star, Z_star)
    assert np.array_equal(estimate_interaction("current", xy, Z, xy_star, None), L)
    assert np.array_equal(estimate_interaction("desired", xy, None, xy_star, Z_star), L_star)
    np.testing.assert_allclose(
        estimate_interaction("mean", xy, Z, xy_star, Z_star), (L + L_star) / 2, atol=1e-15
    )
    mean_pinv = estimate_interaction("mean_pinv", xy, Z, xy_star, Z_star)
    np.testing.assert_allclose(
        np.linalg.pinv(mean_pinv),
        (np.linalg.pinv(L) + np.linalg.pinv(L_star)) / 2,
        rtol=0,
        atol=1e-9,
    )
    # The two "means" are different estimates.
    assert np.abs(np.linalg.pinv(mean_pinv) - np.linalg.pinv((L + L_star) / 2)).max() > 1e-3


def test_features_from_pixels_undo_distortion() -> None:
    cam = sim_camera()
    P_c = np.array([[0.02, -0.01, 0.12], [-0.03, 0.02, 0.15], [0.0, 0.0, 0.2]])
    f = PointFeatures.from_pixels(cam, cam.project(P_c))
    np.testing.assert_allclose(f.xy, P_c[:, :2] / P_c[:, 2:], rtol=0, atol=1e-10)
    assert f.Z is None and f.n == 3
    g = PointFeatures.from_camera_points(P_c)
    np.testing.assert_allclose(g.Z, P_c[:, 2])


def test_ippe_square_order_and_depths() -> None:
    """Corners in our order (block frame (+,+), (-,+), (-,-), (+,-)) give the square's pose
    and depths, for a camera looking down at the top face and for an oblique view."""
    side = 0.021
    R_down = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    cam = sim_camera()
    for T_block_camera in (
        make_T(R_down, [0.004, -0.003, 0.12]),
        make_T(rot_z(0.7) @ rot_y(0.3) @ R_down, [0.03, 0.01, 0.14]),
    ):
        T_camera_block = inv_T(T_block_camera)
        P_c = transform_points(T_camera_block, square_object_points(side))
        xy = PointFeatures.from_pixels(cam, cam.project(P_c)).xy
        # IPPE's rotation is good to ~1e-8 (sqrt of machine epsilon) for a frontal view.
        np.testing.assert_allclose(square_pose(xy, side), T_camera_block, rtol=0, atol=1e-7)
        np.testing.assert_allclose(square_depths(xy, side), P_c[:, 2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            depths_from_pose(T_camera_block, square_object_points(side)), P_c[:, 2]
        )
    # The mapping is the one OpenCV documents for SOLVEPNP_IPPE_SQUARE.
    h = side / 2
    ippe = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
    np.testing.assert_array_equal(square_object_points(side)[list(IPPE_FROM_OURS)], ippe)


def test_square_depths_do_not_depend_on_the_corner_cycle() -> None:
    """Any order that goes round the square (other start, other direction) gives every corner
    its own depth: the square's symmetries are rigid motions."""
    side = 0.021
    R_down = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    T_camera_block = inv_T(make_T(rot_z(0.7) @ rot_y(0.3) @ R_down, [0.03, 0.01, 0.14]))
    P_c = transform_points(T_camera_block, square_object_points(side))
    xy = P_c[:, :2] / P_c[:, 2:]
    for perm in ([1, 2, 3, 0], [2, 3, 0, 1], [3, 2, 1, 0], [0, 3, 2, 1]):
        np.testing.assert_allclose(square_depths(xy[perm], side), P_c[perm, 2], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# edge cases


def test_interaction_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="positive"):
        interaction_matrix([[0.0, 0.0]], [0.0])
    with pytest.raises(ValueError, match="N x 2"):
        interaction_matrix([0.0, 0.0], [1.0])
    with pytest.raises(ValueError, match="unknown interaction choice"):
        estimate_interaction("median", [[0, 0]], [1], [[0, 0]], [1])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="needs the desired depths"):
        estimate_interaction("mean", [[0, 0]], [1], [[0, 0]], None)
    with pytest.raises(ValueError, match="needs the current depths"):
        estimate_interaction("current", [[0, 0]], None, [[0, 0]], [1])


def test_features_reject_points_behind_and_unmappable_pixels() -> None:
    with pytest.raises(ValueError, match="not in front"):
        PointFeatures.from_camera_points([[0.0, 0.0, -1.0]])
    cam = sim_camera()
    with pytest.raises(ValueError, match="no normalized preimage"):
        PointFeatures.from_pixels(cam, [[-0.4, -0.4]])  # extreme corner beyond the lens fold
    with pytest.raises(ValueError, match="4 x 2"):
        square_pose(np.zeros((3, 2)), 0.02)
