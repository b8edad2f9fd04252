"""Tests for picker.camera: projection, distortion vs OpenCV, normalize, files and their errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from picker.camera import CameraModel, load_camera, save_opencv_yaml, save_ros_yaml, sim_camera
from picker.errors import ConfigError
from picker.paths import data_path

SIM_K = np.array([[683.23, 0.0, 322.1226], [0.0, 683.23, 222.6395], [0.0, 0.0, 1.0]])
SIM_DIST = np.array([0.2024, -1.2111, 0.0037, 0.0019, 0.0])

# Distortion sets for the cv2 comparison: the sim camera, none, strong barrel with k3,
# pincushion, tangential-heavy. Keys name them in test ids.
DIST_SETS = {
    "sim": SIM_DIST,
    "none": np.zeros(5),
    "barrel_k3": np.array([-0.35, 0.12, 0.0, 0.0, -0.02]),
    "pincushion": np.array([0.08, 0.01, -0.001, 0.0005, 0.002]),
    "tangential": np.array([0.0, 0.0, 0.02, -0.015, 0.0]),
}


def _camera(dist: np.ndarray, fx: float = 683.23, fy: float = 690.5) -> CameraModel:
    K = np.array([[fx, 0.0, 318.7], [0.0, fy, 244.1], [0.0, 0.0, 1.0]])
    return CameraModel(K, dist, 640, 480)


def _random_points(rng: np.random.Generator, n: int, half_fov: float) -> np.ndarray:
    """N x 3 camera points with X/Z, Y/Z within +-half_fov and depths 0.1..2 m."""
    Z = rng.uniform(0.1, 2.0, n)
    xy = rng.uniform(-half_fov, half_fov, (n, 2))
    return np.column_stack([xy * Z[:, None], Z])


def _cv2_project(cam: CameraModel, P: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    return uv.reshape(-1, 2)


def _pixel_grid(cam: CameraModel, step_px: float) -> np.ndarray:
    """Pixel positions covering the whole sensor, edges included."""
    u, v = np.meshgrid(
        np.arange(-0.5, cam.width - 0.5 + 1e-9, step_px),
        np.arange(-0.5, cam.height - 0.5 + 1e-9, step_px),
    )
    return np.column_stack([u.ravel(), v.ravel()])


# ---------------------------------------------------------------------------------------------
# Smoke


def test_sim_camera_loads_with_properties() -> None:
    cam = sim_camera()
    assert (cam.width, cam.height) == (640, 480)
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.skew) == (683.23, 683.23, 322.1226, 222.6395, 0)
    assert "640x480" in repr(cam) and "k2=-1.2111" in repr(cam)


def test_project_principal_axis_hits_principal_point() -> None:
    cam = sim_camera()
    uv = cam.project(np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 3.0]]))
    np.testing.assert_allclose(uv, [[cam.cx, cam.cy]] * 2, atol=1e-12)


def test_shapes_follow_points_as_rows() -> None:
    cam = sim_camera()
    assert cam.project(np.zeros((0, 3))).shape == (0, 2)
    assert cam.project(np.array([0.01, 0.02, 1.0])).shape == (2,)
    assert cam.normalize(np.full((4, 5, 2), 300.0)).shape == (4, 5, 2)
    assert cam.distort(np.zeros((7, 2))).shape == (7, 2)
    with pytest.raises(ValueError, match="x 3"):
        cam.project(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="x 2"):
        cam.normalize(np.zeros((5, 3)))


# ---------------------------------------------------------------------------------------------
# Correctness against OpenCV


@pytest.mark.parametrize("name", DIST_SETS)
def test_distort_matches_cv2_project_points(name: str) -> None:
    cam = _camera(DIST_SETS[name])
    P = _random_points(np.random.default_rng(3), 5000, half_fov=0.6)
    ours = cam.distort(P[:, :2] / P[:, 2:])
    np.testing.assert_allclose(ours, _cv2_project(cam, P), rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", DIST_SETS)
def test_project_matches_cv2_inside_field_of_view(name: str) -> None:
    cam = _camera(DIST_SETS[name])
    # +-0.45 rad of tangent stays inside every set's fold and covers the image.
    P = _random_points(np.random.default_rng(4), 5000, half_fov=0.45)
    ours = cam.project(P)
    assert not np.isnan(ours).any()
    np.testing.assert_allclose(ours, _cv2_project(cam, P), rtol=0, atol=1e-6)


def test_normalize_matches_tightly_iterated_cv2_undistort_points() -> None:
    cam = sim_camera()
    uv = np.random.default_rng(5).uniform([100, 80], [540, 400], (2000, 2))
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    ref = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, cam.dist, criteria=crit)
    np.testing.assert_allclose(cam.normalize(uv), ref.reshape(-1, 2), rtol=0, atol=1e-9)


def test_skew_enters_projection_and_normalize() -> None:
    K = SIM_K.copy()
    K[0, 1] = -1.4685  # the seed's calibrated skew
    cam = CameraModel(K, SIM_DIST, 640, 480)
    xy = np.array([[0.1, -0.2], [0.3, 0.25]])
    no_skew = sim_camera().distort(xy)
    uv = cam.distort(xy)
    # u gains skew * y_distorted; v is untouched.
    y_d = (no_skew[:, 1] - cam.cy) / cam.fy
    np.testing.assert_allclose(uv[:, 0] - no_skew[:, 0], -1.4685 * y_d, atol=1e-12)
    np.testing.assert_allclose(uv[:, 1], no_skew[:, 1], atol=1e-12)
    np.testing.assert_allclose(cam.normalize(uv), xy, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Round trips through normalize


def test_pixels_normalize_then_distort_back_over_whole_image() -> None:
    cam = sim_camera()
    uv = _pixel_grid(cam, 2.0)
    xy = cam.normalize(uv)
    ok = ~np.isnan(xy).any(axis=1)
    # Only the extreme corners lie beyond the image of the distortion's fold.
    assert ok.mean() > 0.995
    r_d = np.hypot((uv[~ok, 0] - cam.cx) / cam.fx, (uv[~ok, 1] - cam.cy) / cam.fy)
    assert r_d.min() > 0.55
    np.testing.assert_allclose(cam.distort(xy[ok]), uv[ok], rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", DIST_SETS)
def test_point_to_pixel_to_normalized_equals_x_over_z(name: str) -> None:
    cam = _camera(DIST_SETS[name])
    P = _random_points(np.random.default_rng(6), 5000, half_fov=0.45)
    xy = cam.normalize(cam.project(P))
    np.testing.assert_allclose(xy, P[:, :2] / P[:, 2:], rtol=0, atol=1e-9)


def test_normalize_is_accurate_right_up_to_the_fold() -> None:
    cam = sim_camera()
    rng = np.random.default_rng(7)
    theta = rng.uniform(0, 2 * np.pi, 5000)
    r = cam.fold_radius * rng.uniform(0.9, 0.9999, 5000)
    P = np.column_stack([r * np.cos(theta), r * np.sin(theta), np.ones_like(r)])
    uv = cam.project(P)
    imaged = ~np.isnan(uv).any(axis=1)
    assert imaged.mean() > 0.7  # the tangential terms pull the fold in only a little
    np.testing.assert_allclose(cam.normalize(uv[imaged]), P[imaged, :2], rtol=0, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    f=st.floats(300, 1500),
    k1=st.floats(-0.4, 0.4),
    k2=st.floats(-0.3, 0.3),
    p=st.tuples(st.floats(-0.01, 0.01), st.floats(-0.01, 0.01)),
    xy=st.tuples(st.floats(-0.35, 0.35), st.floats(-0.35, 0.35)),
)
def test_normalize_inverts_distort_for_any_mild_camera(
    f: float, k1: float, k2: float, p: tuple[float, float], xy: tuple[float, float]
) -> None:
    cam = CameraModel(np.array([[f, 0, 320], [0, f, 240], [0, 0, 1]]), [k1, k2, *p, 0.0], 640, 480)
    np.testing.assert_allclose(cam.normalize(cam.distort(np.array([xy]))), [xy], atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Edge cases


def test_points_behind_or_on_camera_plane_give_nan_rows() -> None:
    cam = sim_camera()
    uv = cam.project(np.array([[0.1, 0.1, -1.0], [0.1, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    assert np.isnan(uv[:2]).all()
    assert not np.isnan(uv[2]).any()


def test_points_beyond_fold_give_nan_not_a_folded_back_pixel() -> None:
    cam = sim_camera()
    assert cam.fold_radius == pytest.approx(0.677931, abs=1e-6)
    far = np.array([[0.9, 0.0, 1.0]])  # 42 deg off-axis, beyond the fold at 34 deg
    at_fold = np.array([[cam.fold_radius, 0.0]])
    # The raw polynomial would fold it back into the image, nearer the centre than the fold:
    folded = cam.distort(far[:, :2])
    assert cam.in_image(folded)[0]
    assert cam.cx < folded[0, 0] < cam.distort(at_fold)[0, 0]
    assert np.isnan(cam.project(far)).all()


def test_normalize_marks_pixels_without_preimage_and_nan_input() -> None:
    cam = sim_camera()
    xy = cam.normalize(np.array([[-0.5, -0.5], [639.4, 479.4], [np.nan, 10.0], [320.0, 240.0]]))
    assert np.isnan(xy[:3]).all()
    assert not np.isnan(xy[3]).any()


def test_undistorted_keeps_intrinsics_and_is_a_pinhole() -> None:
    cam = sim_camera()
    ideal = cam.undistorted()
    np.testing.assert_array_equal(ideal.K, cam.K)
    np.testing.assert_array_equal(ideal.dist, np.zeros(5))
    P = np.array([[0.2, -0.1, 1.0]])
    np.testing.assert_allclose(ideal.project(P), [[683.23 * 0.2 + 322.1226, 222.6395 - 68.323]])
    assert ideal.fold_radius == np.inf


def test_in_image_uses_pixel_centres_and_margin() -> None:
    cam = sim_camera()
    uv = np.array([[-0.5, 0.0], [-0.51, 0.0], [639.49, 479.49], [639.5, 0.0], [np.nan, 5.0]])
    np.testing.assert_array_equal(cam.in_image(uv), [True, False, True, False, False])
    np.testing.assert_array_equal(
        cam.in_image(np.array([[5.0, 100.0], [4.0, 100.0]]), margin_px=5.0), [True, False]
    )


def test_model_is_immutable() -> None:
    cam = sim_camera()
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        cam.width = 10  # type: ignore[misc]


@pytest.mark.parametrize(
    ("K", "dist", "size", "match"),
    [
        (SIM_K[:, :2], SIM_DIST, (640, 480), "3x3"),
        (SIM_K, SIM_DIST[:4], (640, 480), "5 values"),
        (np.where(SIM_K == 683.23, -1.0, SIM_K), SIM_DIST, (640, 480), "positive"),
        (SIM_K, [np.nan, 0, 0, 0, 0], (640, 480), "non-finite"),
        (SIM_K, SIM_DIST, (0, 480), "image_width"),
        (SIM_K, SIM_DIST, (320, 240), "principal point"),
    ],
)
def test_constructor_rejects_bad_parameters(K, dist, size, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CameraModel(np.asarray(K), np.asarray(dist), *size)


# ---------------------------------------------------------------------------------------------
# Files: round trips and OpenCV interop


@pytest.mark.parametrize("save", [save_opencv_yaml, save_ros_yaml])
def test_save_load_round_trip_is_exact(save, tmp_path: Path) -> None:
    K = np.array([[612.345678901234, 0.25, 301.5], [0, 615.0000001, 250.125], [0, 0, 1]])
    cam = CameraModel(K, np.array([1e-5, -0.123456789012345, 3.3e-7, -2e-4, 0.0]), 640, 480)
    path = tmp_path / "cam.yaml"
    save(cam, path)
    assert load_camera(path) == cam
    assert [p.name for p in tmp_path.iterdir()] == ["cam.yaml"]  # atomic: no temp left


def test_cv2_filestorage_reads_saved_opencv_file(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    save_opencv_yaml(sim_camera(), path, comment="provenance line")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        assert fs.getNode("image_width").real() == 640
        assert fs.getNode("image_height").real() == 480
        np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), SIM_K)
        np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat().ravel(), SIM_DIST)
    finally:
        fs.release()


def test_loads_file_written_by_cv2_filestorage(tmp_path: Path) -> None:
    path = tmp_path / "cv2.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "today")
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", SIM_K)
    fs.write("distortion_coefficients", SIM_DIST.reshape(1, 5))
    fs.write("avg_reprojection_error", 0.21)
    fs.release()
    assert load_camera(path) == sim_camera()


def test_ros_file_with_four_coefficients_pads_k3(tmp_path: Path) -> None:
    path = tmp_path / "ros.yaml"
    path.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: lifecam\n"
        "camera_matrix: {rows: 3, cols: 3, data: [683.23, 0, 322.1226, 0, 683.23, 222.6395,"
        " 0, 0, 1]}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 4, data: [0.2024, -1.2111, 0.0037, 0.0019]}\n"
    )
    assert load_camera(path, expect_size=(640, 480)) == sim_camera()


def test_ros_file_has_standard_fields(tmp_path: Path) -> None:
    import yaml

    path = tmp_path / "ros.yaml"
    save_ros_yaml(sim_camera(), path, camera_name="my cam")
    d = yaml.safe_load(path.read_text())
    assert d["camera_name"] == "my cam"
    assert d["distortion_model"] == "plumb_bob"
    assert d["distortion_coefficients"] == {"rows": 1, "cols": 5, "data": list(SIM_DIST)}
    assert d["rectification_matrix"]["data"] == list(np.eye(3).ravel())
    P = np.array(d["projection_matrix"]["data"]).reshape(3, 4)
    np.testing.assert_array_equal(P, np.hstack([SIM_K, np.zeros((3, 1))]))


# ---------------------------------------------------------------------------------------------
# Files: bad input names the file, the key and the problem

_GOOD_OPENCV = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 683.23, 0., 322.1226, 0., 683.23, 222.6395, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ 0.2024, -1.2111, 0.0037, 0.0019, 0. ]
"""

_K_DATA = "683.23, 0., 322.1226, 0., 683.23, 222.6395, 0., 0., 1."


def _edit(old: str, new: str) -> str:
    assert old in _GOOD_OPENCV
    return _GOOD_OPENCV.replace(old, new)


BAD_FILES = {
    "not_yaml": ("image_width: [640\nimage_height: 480\n", None, "not valid YAML"),
    "not_mapping": ("- 1\n- 2\n", None, "mapping"),
    "missing_width": (_edit("image_width: 640\n", ""), "image_width", "missing"),
    "zero_height": (_edit("image_height: 480", "image_height: 0"), "image_height", "positive"),
    "float_width": (_edit("image_width: 640", "image_width: 640.5"), "image_width", "integer"),
    "missing_K": (_GOOD_OPENCV.split("camera_matrix")[0], "camera_matrix", "missing"),
    "K_3x2": (
        _edit(
            f"cols: 3\n   dt: d\n   data: [ {_K_DATA} ]",
            "cols: 2\n   dt: d\n   data: [ 1, 0, 0, 1, 0, 0 ]",
        ),
        "camera_matrix",
        "3x3, got 3x2",
    ),
    "K_count": (_edit(" 0., 0., 1. ]", " 0., 0. ]"), "camera_matrix", "8 values"),
    "K_text": (_edit("683.23, 0., 322", "683.23, abc, 322"), "camera_matrix", "not a number"),
    "K_nan": (_edit("683.23, 0., 322", "683.23, .nan, 322"), "camera_matrix", "non-finite"),
    "fx_negative": (_edit("683.23, 0., 322", "-683.23, 0., 322"), "camera_matrix", "positive"),
    "pp_outside": (_edit("322.1226", "700.0"), "camera_matrix", "inconsistent with image size"),
    "dist_3": (
        _edit(
            "rows: 5\n   cols: 1\n   dt: d\n   data: [ 0.2024, -1.2111, 0.0037, 0.0019, 0. ]",
            "rows: 3\n   cols: 1\n   dt: d\n   data: [ 0.2024, -1.2111, 0.0037 ]",
        ),
        "distortion_coefficients",
        "4, 5 or 8 values",
    ),
    "dist_6": (  # 8 is the rational model; 6 is nothing OpenCV writes
        _edit(
            "rows: 5\n   cols: 1\n   dt: d\n   data: [ 0.2024, -1.2111, 0.0037, 0.0019, 0. ]",
            "rows: 6\n   cols: 1\n   dt: d\n   data: [ 0.2, -1.2, 0.0, 0.0, 0., 0. ]",
        ),
        "distortion_coefficients",
        "got 6x1",
    ),
    "dist_inf": (_edit("0.0019, 0. ]", "0.0019, .inf ]"), "distortion_coefficients", "non-finite"),
    "dist_scalar": (
        _GOOD_OPENCV.split("distortion_coefficients")[0] + "distortion_coefficients: 0.2\n",
        "distortion_coefficients",
        "matrix with rows, cols and data",
    ),
    "ros_model": (
        "image_width: 640\nimage_height: 480\ncamera_name: c\n"
        f"camera_matrix: {{rows: 3, cols: 3, data: [{_K_DATA}]}}\n"
        "distortion_model: equidistant\n"
        "distortion_coefficients: {rows: 1, cols: 4, data: [0, 0, 0, 0]}\n",
        "distortion_model",
        "unsupported",
    ),
    "ros_projection": (
        "image_width: 640\nimage_height: 480\ncamera_name: c\n"
        f"camera_matrix: {{rows: 3, cols: 3, data: [{_K_DATA}]}}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n"
        f"projection_matrix: {{rows: 3, cols: 3, data: [{_K_DATA}]}}\n",
        "projection_matrix",
        "3x4",
    ),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_bad_file_raises_config_error_naming_file_key_problem(case: str, tmp_path: Path) -> None:
    text, key, problem = BAD_FILES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_camera(path)
    err = info.value
    msg = str(err)
    assert str(path) in msg
    assert problem in msg
    assert err.key == key
    if key:
        assert key in msg
    # Our error, not one from yaml/cv2 chained underneath.
    assert err.__cause__ is None


def test_the_good_template_itself_loads(tmp_path: Path) -> None:
    # Guards the bad-file cases: each fails for its edit, not for a broken template.
    path = tmp_path / "good.yaml"
    path.write_text(_GOOD_OPENCV)
    assert load_camera(path) == sim_camera()


def test_missing_file_and_directory_and_binary(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match=r"nope\.yaml: file not found"):
        load_camera(missing)
    with pytest.raises(ConfigError, match="is a directory"):
        load_camera(tmp_path)
    binary = tmp_path / "img.yaml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(ConfigError, match=r"img\.yaml: not a text"):
        load_camera(binary)


def test_expect_size_mismatch_is_rejected() -> None:
    path = data_path("calibration", "sim_camera.yaml")
    with pytest.raises(ConfigError, match=r"640x480 does not match the expected 1280x720") as info:
        load_camera(path, expect_size=(1280, 720))
    assert str(path) in str(info.value)


# ---------------------------------------------------------------------------------------------
# The shipped sim camera


def test_sim_camera_file_holds_seed_003_table_3() -> None:
    path = data_path("calibration", "sim_camera.yaml")
    text = path.read_text()
    assert text.startswith("%YAML:1.0\n")
    assert "seed 003 Table 3" in text and "LifeCam HD-3000" in text
    cam = load_camera(path)
    np.testing.assert_array_equal(cam.K, SIM_K)
    np.testing.assert_array_equal(cam.dist, SIM_DIST)
    assert cam.size == (640, 480)


def test_docstring_examples_hold() -> None:
    import doctest

    import picker.camera

    result = doctest.testmod(picker.camera, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 3
    assert result.failed == 0
