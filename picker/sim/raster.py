"""Rasterising into the renderer's ideal pinhole canvas, shared by the renderer and the
props it draws (boards, distractors): sub-pixel polygons and the sensor's rays."""

from __future__ import annotations

import cv2
import numpy as np

from picker.camera import CameraModel

__all__ = ["NEAR", "SHIFT", "SUPERSAMPLE", "fill_aa", "fill_exact", "sensor_rays"]

SHIFT = 4  # fixed-point bits for polygon vertices: 1/16 px
SUPERSAMPLE = 8  # fill_exact's subdivision of a pixel, per axis
NEAR = 0.01  # m; faces (and props) with a vertex nearer than this are not drawn


def fill_aa(canvas: np.ndarray, poly_px: np.ndarray, color: tuple) -> None:
    """An anti-aliased polygon at sub-pixel vertices (canvas px, in 1/16 px steps)."""
    fixed = np.round(poly_px * (1 << SHIFT)).astype(np.int32)
    cv2.fillPoly(canvas, [fixed], color, cv2.LINE_AA, SHIFT)


def fill_exact(canvas: np.ndarray, poly_px: np.ndarray, color_bgr: np.ndarray) -> None:
    """Blend a polygon into the canvas by its exact area coverage of each pixel.

    OpenCV's anti-aliased ``fillPoly`` shifts edges by up to a few tenths of a pixel, which
    would bias the fiducials' centroids; so the fiducials are rasterised 8x finer in a small
    patch and box-filtered down (pixel i covers [i - 0.5, i + 0.5]).
    """
    h_c, w_c = canvas.shape[:2]
    x0, y0 = np.floor(poly_px.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(poly_px.max(axis=0)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w_c), min(y1, h_c)
    if x1 <= x0 or y1 <= y0:
        return
    ss = SUPERSAMPLE
    mask = np.zeros(((y1 - y0) * ss, (x1 - x0) * ss), np.uint8)
    local = (poly_px - [x0, y0] + 0.5) * ss - 0.5
    cv2.fillPoly(mask, [np.round(local * (1 << SHIFT)).astype(np.int32)], 255, cv2.LINE_8, SHIFT)
    alpha = cv2.resize(mask, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA).astype(np.float32)
    alpha = (alpha / 255.0)[..., None]
    roi = canvas[y0:y1, x0:x1]
    roi[:] = (roi * (1.0 - alpha) + color_bgr * alpha + 0.5).astype(np.uint8)


def sensor_rays(camera: CameraModel, uv_px: np.ndarray) -> np.ndarray:
    """Normalized rays seen by sensor pixels (N x 2).

    Strong radial distortion (the sim camera's k2 = -1.21) folds back before the image
    corners: no ray maps there and ``normalize`` gives nan. A real lens still images those
    pixels, so continue the radial mapping past the fold proportionally; the model's own
    ``project`` reports such points as out of the image, so ground truth never uses them.
    """
    xy = camera.normalize(uv_px)
    bad = ~np.isfinite(xy).all(axis=1)
    if bad.any():
        r_f = camera.fold_radius
        # the radial factor at the fold, for the 5- and the 8-coefficient (rational) model
        d = list(camera.dist) + [0.0] * (8 - len(camera.dist))
        k1, k2, _, _, k3, k4, k5, k6 = d
        s = r_f * r_f
        radial = (1 + k1 * s + k2 * s * s + k3 * s**3) / (1 + k4 * s + k5 * s * s + k6 * s**3)
        r_dmax = r_f * radial
        yd = (uv_px[bad, 1] - camera.cy) / camera.fy
        xd = (uv_px[bad, 0] - camera.cx - camera.skew * yd) / camera.fx
        xy[bad] = np.column_stack([xd, yd]) * (r_f / r_dmax)
    return xy
