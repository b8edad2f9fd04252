"""Camera files at the float extremes: a focal length of 1e308 or 1e-300 px (a typo, or
another unit) and absurd image sizes are refused by name, not loaded to project nonsense."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from picker.camera import CameraModel, load_camera, save_opencv_yaml, sim_camera
from picker.camera.checks import FOCAL_RANGE, model_problem
from picker.errors import ConfigError


def _K(fx: float, fy: float = 500.0, skew: float = 0.0) -> np.ndarray:
    return np.array([[fx, skew, 320.0], [0.0, fy, 240.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    ("K", "size", "named"),
    [
        (_K(1e308), (640, 480), "fx = 1e+308 px"),
        (_K(1e-300), (640, 480), "fx = 1e-300 px"),
        (_K(500.0, 0.5), (640, 480), "fy = 0.5 px"),
        (_K(500.0, skew=1e6), (640, 480), "skew 1e+06"),
        (_K(500.0), (10**9, 480), "image_width"),
    ],
)
def test_absurd_intrinsics_are_refused(K: np.ndarray, size: tuple[int, int], named: str) -> None:
    problem = model_problem(K, np.zeros(5), *size)
    assert problem is not None and named in f"{problem[0]} {problem[1]}", problem
    with pytest.raises(ValueError, match=named.split()[0]):
        CameraModel(K, np.zeros(5), *size)


def test_absurd_focal_length_in_a_file_names_file_and_key(tmp_path: Path) -> None:
    good = sim_camera()
    path = tmp_path / "cam.yaml"
    save_opencv_yaml(good, path)
    text = path.read_text().replace(repr(float(good.fx)), "1e308", 1)
    assert "1e308" in text
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"cam\.yaml: camera_matrix: fx = 1e\+308 px"):
        load_camera(path)


def test_real_lenses_stay_inside_the_range() -> None:
    # the sim camera (~90 deg wide) and ViSP's (f 607 px on 640 px) are far inside
    for fx, w in ((sim_camera().fx, 640), (607.6, 640)):
        assert FOCAL_RANGE[0] * 5 < fx / w < FOCAL_RANGE[1] / 5


def test_a_calibration_that_gives_no_camera_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """calibrateCamera on degenerate views can answer with a focal length of millipixels:
    an error saying so (was a ValueError traceback from the camera model)."""
    from _calib_helpers import CHESSBOARD, rendered_set

    from picker.calibration import intrinsics as cal
    from picker.errors import PickerError

    sess = rendered_set("chessboard")
    records = [dataclasses.replace(v.record) for v in sess.views[:8]]  # the cache stays as is
    real = cal._run

    def degenerate(*a, **k):
        rms, K, *rest = real(*a, **k)
        K = K.copy()
        K[0, 0] = 1e-3
        return (rms, K, *rest)

    monkeypatch.setattr(cal, "_run", degenerate)
    with pytest.raises(PickerError, match="the views give no sound camera .*fx = 0.001 px"):
        cal.calibrate_intrinsics(records, (640, 480), CHESSBOARD, min_views=8)
