"""What makes a camera's parameters sound: the checks :class:`~picker.camera.CameraModel`
and the camera files apply, with the file keys to name."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["DIST_SIZES", "FOCAL_RANGE", "MAX_IMAGE_PX", "model_problem", "shape_str"]

#: Distortion vector lengths the model supports: plumb_bob and rational.
DIST_SIZES = (5, 8)
#: Focal lengths [px] a camera file may hold, in image widths: 0.1 is a 157 deg field of
#: view (wider than any pinhole-model lens), 100 is 0.6 deg (a telescope). Outside, the
#: value is a typo or another unit (fx = 1e308 or 1e-300 loaded and projected nonsense).
FOCAL_RANGE = (0.1, 100.0)
#: The largest image side [px] accepted (sensors stop well below).
MAX_IMAGE_PX = 32768


def model_problem(
    K: np.ndarray, dist: np.ndarray, width: int, height: int
) -> tuple[str, str] | None:
    """First problem with a camera's parameters as ``(key, problem)``, or None if it is sound.

    Keys are the file keys, so :func:`load_camera` can name them.
    """
    for key, value in (("image_width", width), ("image_height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            return key, f"must be an integer number of pixels, got {value!r}"
        if value <= 0:
            return key, f"must be positive, got {value}"
        if value > MAX_IMAGE_PX:
            return key, f"{value} px is no camera's (at most {MAX_IMAGE_PX})"
    if K.shape != (3, 3):
        return "camera_matrix", f"must be 3x3, got shape {shape_str(K.shape)}"
    if not np.all(np.isfinite(K)):
        return "camera_matrix", "contains non-finite values (nan or inf)"
    if dist.ndim != 1 or dist.size not in DIST_SIZES:
        return (
            "distortion_coefficients",
            f"must have 5 values (plumb_bob) or 8 (rational), got {dist.size}",
        )
    if not np.all(np.isfinite(dist)):
        return "distortion_coefficients", "contains non-finite values (nan or inf)"
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        return "camera_matrix", f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}"
    lo, hi = FOCAL_RANGE
    for name, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if not lo * width <= f <= hi * width:
            return (
                "camera_matrix",
                f"{name} = {f:g} px is no lens's for a {width} px wide image (between "
                f"{lo:g} and {hi:g} times the width: a field of view from "
                f"{_fov_deg(hi):.1f} to {_fov_deg(lo):.0f} deg)",
            )
    if abs(K[0, 1]) > K[0, 0]:
        return "camera_matrix", f"skew {K[0, 1]:g} is larger than fx = {K[0, 0]:g}"
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        return "camera_matrix", "must be upper triangular with last row [0, 0, 1]"
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx <= width and 0 <= cy <= height):
        return (
            "camera_matrix",
            f"principal point ({cx:g}, {cy:g}) is outside the {width}x{height} image "
            "(inconsistent with image size)",
        )
    return None


def _fov_deg(f_over_width: float) -> float:
    """Horizontal field of view [deg] of a pinhole whose focal length is this many widths."""
    return math.degrees(2 * math.atan(0.5 / f_over_width))


def shape_str(shape: tuple[int, ...]) -> str:
    """``"3x3"``: an array shape as messages write it."""
    return "x".join(str(s) for s in shape) if shape else "scalar"
