"""The 8-coefficient rational model: project/normalize against OpenCV, files both ways."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from picker.camera import CameraModel, load_camera, save_opencv_yaml, save_ros_yaml

K = np.array([[640.0, 0.0, 318.0], [0.0, 642.0, 241.0], [0.0, 0.0, 1.0]])
DIST8 = np.array([0.35, -0.2, 0.001, -0.0015, 0.05, 0.4, 0.05, 0.02])


def rational() -> CameraModel:
    return CameraModel(K, DIST8, 640, 480)


def test_project_matches_opencv_projectpoints() -> None:
    cam = rational()
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-0.3, 0.3, (200, 2)), rng.uniform(0.5, 1.5, 200)])
    ours = cam.project(P)
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, DIST8)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-9)


def test_normalize_inverts_distort_to_the_image_corners() -> None:
    cam = rational()
    u, v = np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25))
    uv = np.column_stack([u.ravel(), v.ravel()])
    xy = cam.normalize(uv)
    assert np.isfinite(xy).all()
    np.testing.assert_allclose(cam.distort(xy), uv, atol=1e-6)
    # and agrees with OpenCV's (iterative) undistortPoints where that converges (centre)
    centre = uv[np.hypot(uv[:, 0] - 320, uv[:, 1] - 240) < 150]
    ref = cv2.undistortPoints(
        centre.reshape(-1, 1, 2),
        K,
        DIST8,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12),
    ).reshape(-1, 2)
    np.testing.assert_allclose(cam.normalize(centre), ref, atol=1e-7)


def test_rational_fold_radius_from_the_denominator() -> None:
    # k4 < 0 puts a pole at r^2 = 1/|k4| = 4: the domain ends before r = 2.
    cam = CameraModel(K, [0.0, 0, 0, 0, 0, -0.25, 0, 0], 640, 480)
    assert 0 < cam.fold_radius <= 2.0
    assert rational().undistorted().dist.shape == (8,)


def test_opencv_file_round_trip_read_by_filestorage(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    save_opencv_yaml(rational(), path, extra={"avg_reprojection_error": 0.123})
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), K)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().ravel(), DIST8)
    assert fs.getNode("avg_reprojection_error").real() == 0.123
    assert int(fs.getNode("image_width").real()) == 640
    fs.release()
    assert load_camera(path) == rational()


def test_ros_file_says_rational_polynomial_and_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "ros.yaml"
    assert save_ros_yaml(rational(), path) is None
    d = yaml.safe_load(path.read_text())
    assert d["distortion_model"] == "rational_polynomial"
    assert d["distortion_coefficients"]["cols"] == 8
    assert load_camera(path) == rational()
    bak = save_ros_yaml(rational(), path, backup=True)
    assert bak is not None and bak.read_text() == path.read_text()
