"""The camera model and its files.

:class:`CameraModel` (:mod:`picker.camera.model`): pinhole intrinsics with OpenCV's
5-coefficient ("plumb_bob") or 8-coefficient rational distortion; ``project`` and
``normalize``. :mod:`picker.camera.files`: OpenCV ``cv2.FileStorage`` and ROS ``camera_info``
YAML.

Examples:
    >>> cam = CameraModel(np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
    ...                   np.zeros(5), 640, 480)
    >>> cam.project(np.array([[0.1, 0.0, 1.0]]))
    array([[380., 240.]])
    >>> sim_camera().project(np.array([[0.0, 0.0, 0.5]]))  # on the axis: principal point
    array([[322.1226, 222.6395]])
    >>> from picker.paths import data_path
    >>> load_camera(data_path("calibration", "sim_camera.yaml"), expect_size=(640, 480)).fx
    683.23
    >>> rational = CameraModel(cam.K, [0.1, -0.05, 0, 0, 0, 0.02, 0, 0], 640, 480)
    >>> bool(np.allclose(rational.distort(rational.normalize(np.array([[600.0, 400.0]]))),
    ...                  [[600.0, 400.0]]))
    True
"""

from __future__ import annotations

import numpy as np

from picker.camera.files import load_camera, save_opencv_yaml, save_ros_yaml, sim_camera
from picker.camera.model import DIST_SIZES, CameraModel

__all__ = [
    "DIST_SIZES",
    "CameraModel",
    "load_camera",
    "save_opencv_yaml",
    "save_ros_yaml",
    "sim_camera",
]
_ = np  # used by the examples above
