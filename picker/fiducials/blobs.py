"""Red blobs: the two-band HSV threshold, connected components and shape filters.

:func:`extract_blobs` keeps the components of :func:`red_mask` whose area, equivalent
ellipse and solidity fit a fiducial square, each with a sub-pixel centroid.

Centroids (:mod:`~picker.fiducials.centroids`): redness-weighted by default; with the
camera model, corrected for lens distortion so that a centroid is the image of the
fiducial's centre everywhere in the image, not only near the principal point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from picker.camera import CameraModel
from picker.fiducials.centroids import undistort_centroids, weighted_moments
from picker.fiducials.config import FiducialConfig

__all__ = ["Blob", "Roi", "extract_blobs", "red_mask"]

#: A region of interest ``(x0, y0, x1, y1)`` in pixels.
Roi = tuple[float, float, float, float]


@dataclass(frozen=True)
class Blob:
    """One red blob that passed the area, axis-ratio and solidity filters.

    Attributes:
        centroid_px: (2,) sub-pixel centre (x, y) in full-image pixels: the pixel centroid,
            or, when extracted with a camera model, the image of the undistorted blob's
            centroid (the image of the fiducial's centre).
        area_px: pixel count of the cleaned mask.
        axis_ratio: minor/major axis of the equivalent ellipse (1 for a square or disc).
        solidity: area / convex-hull area, both counted in pixels.
        bbox: (x0, y0, x1, y1) integer pixel bounds of the mask, x1 and y1 exclusive.
    """

    centroid_px: np.ndarray
    area_px: float
    axis_ratio: float
    solidity: float
    bbox: tuple[int, int, int, int]


def _clip_roi(roi: Roi | None, width: int, height: int) -> tuple[int, int, int, int]:
    """Integer crop bounds (x1, y1 exclusive) that cover ``roi``, clipped to the image."""
    if roi is None:
        return 0, 0, width, height
    x0, y0, x1, y1 = roi
    return (
        max(0, math.floor(x0)),
        max(0, math.floor(y0)),
        min(width, math.ceil(x1) + 1),
        min(height, math.ceil(y1) + 1),
    )


def _kernel(side: int) -> np.ndarray | None:
    """A square morphology kernel of ``side`` px, or None for 1 (no-op)."""
    return None if side <= 1 else np.ones((side, side), np.uint8)


def red_mask(image_bgr: np.ndarray, cfg: FiducialConfig) -> np.ndarray:
    """Thresholded red (both hue bands), opened then closed: uint8 0/255, H x W.

    Example:
        >>> from picker.fiducials import load_config
        >>> img = np.full((40, 40, 3), 200, np.uint8)
        >>> img[10:20, 10:20] = (25, 20, 200)  # tape red (BGR)
        >>> int(np.count_nonzero(red_mask(img, load_config())))
        100
    """
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    s, v = cfg.sat_min, cfg.val_min
    mask = cv2.inRange(hsv, (0, s, v), (cfg.hue_low_max, 255, 255))
    mask = cv2.bitwise_or(mask, cv2.inRange(hsv, (cfg.hue_high_min, s, v), (179, 255, 255)))
    k = _kernel(cfg.open_px)
    if k is not None:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
    k = _kernel(cfg.close_px)
    if k is not None:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    return mask


def extract_blobs(
    image_bgr: np.ndarray,
    cfg: FiducialConfig,
    roi: Roi | None = None,
    camera: CameraModel | None = None,
) -> list[Blob]:
    """Red blobs of plausible fiducial shape, with sub-pixel centroids.

    Blobs touching the image or ``roi`` border are dropped: a cut square's centroid is not
    the square's centre, and reporting it would be a guess.

    Args:
        image_bgr: H x W x 3 uint8.
        cfg: thresholds (:func:`load_config`).
        roi: (x0, y0, x1, y1) pixels to search, e.g. a detection box with a margin.
        camera: the model of the camera that took the image. Given, each centroid is
            corrected for its lens distortion (:func:`~picker.fiducials.centroids.
            undistort_centroids`): the image of the undistorted blob's centre, where the
            plain pixel centroid is off by up to ~0.7 px near the sim camera's corners.
            None keeps the pixel centroid (for an image without distortion, or unknown).

    Returns:
        Blobs in label (raster) order; the order carries no meaning.

    Example:
        >>> from picker.fiducials import load_config
        >>> img = np.full((200, 200, 3), 200, np.uint8)  # grey card, four 20 px red squares
        >>> for x, y in [(50, 50), (130, 50), (50, 130), (130, 130)]:
        ...     img[y : y + 20, x : x + 20] = (25, 20, 200)
        >>> blobs = extract_blobs(img, load_config(), roi=(20, 20, 180, 180))
        >>> np.array([b.centroid_px for b in blobs])
        array([[ 59.5,  59.5],
               [139.5,  59.5],
               [ 59.5, 139.5],
               [139.5, 139.5]])
    """
    H, W = image_bgr.shape[:2]
    cx0, cy0, cx1, cy1 = _clip_roi(roi, W, H)
    if cx1 - cx0 < 3 or cy1 - cy0 < 3:
        return []
    crop = image_bgr[cy0:cy1, cx0:cx1]
    labels, stats, kept = _components(red_mask(crop, cfg), cfg)
    found = [_measure(crop, labels, stats[i], int(i), (cx0, cy0), cfg) for i in kept]
    measured = [m for m in found if m is not None]
    if not measured:
        return []
    P = np.array([m.centre for m in measured], float)
    if camera is not None:
        mu20, mu11, mu02, m00 = np.array([m.moments for m in measured]).T
        cov = np.stack([mu20, mu11, mu11, mu02], axis=-1).reshape(-1, 2, 2) / m00[:, None, None]
        P = undistort_centroids(P, cov, camera)
    return [
        Blob(centroid_px=p.copy(), area_px=m.area, axis_ratio=m.axis_ratio, solidity=m.solidity,
             bbox=m.bbox)
        for p, m in zip(P, measured, strict=True)
    ]  # fmt: skip


def _components(mask: np.ndarray, cfg: FiducialConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Connected components of ``mask``: (labels, stats, labels of those whose area fits
    and that do not touch the mask's border)."""
    # GRANA with statistics: 0.43 ms against the default's 1.3 ms on a 640x480 mask (OpenCV
    # 5.1, one core); the labels are the same.
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask, 8, cv2.CV_32S, cv2.CCL_GRANA
    )
    if n <= 1:
        return labels, stats, np.zeros(0, int)
    h_c, w_c = mask.shape
    x, y, w, h, area = (stats[1:, i] for i in range(5))
    keep = (
        (area >= cfg.area_px[0])
        & (area <= cfg.area_px[1])
        & (x > 0)
        & (y > 0)
        & (x + w < w_c)
        & (y + h < h_c)
    )
    return labels, stats, np.flatnonzero(keep) + 1


@dataclass(frozen=True)
class _Measured:
    """One component that passed the shape filters (full-image pixels)."""

    centre: tuple[float, float]
    moments: tuple[float, float, float, float]  # mu20, mu11, mu02, m00
    area: float
    axis_ratio: float
    solidity: float
    bbox: tuple[int, int, int, int]


def _measure(
    crop: np.ndarray,
    labels: np.ndarray,
    stat: np.ndarray,
    i: int,
    offset: tuple[int, int],
    cfg: FiducialConfig,
) -> _Measured | None:
    """Component ``i``'s shape and centroid, or None if its shape is not a fiducial's."""
    h_c, w_c = labels.shape
    cx0, cy0 = offset
    bx, by, bw, bh, a = (int(v) for v in stat)
    pad = cfg.pad_px
    # The blob's box with a ring of pad px (for the weighted centroid's edge pixels).
    px0, py0 = max(bx - pad, 0), max(by - pad, 0)
    px1, py1 = min(bx + bw + pad, w_c), min(by + bh + pad, h_c)
    lab = labels[py0:py1, px0:px1]
    own = (lab == i).view(np.uint8)
    m = cv2.moments(own, binaryImage=True)
    mu20, mu02, mu11 = m["mu20"], m["mu02"], m["mu11"]
    root = math.sqrt((mu20 - mu02) ** 2 + 4.0 * mu11 * mu11)
    lam_max, lam_min = mu20 + mu02 + root, mu20 + mu02 - root
    axis_ratio = math.sqrt(max(lam_min, 0.0) / lam_max) if lam_max > 0 else 0.0
    if axis_ratio < cfg.axis_ratio_min:
        return None
    contours, _ = cv2.findContours(own, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull = cv2.convexHull(np.vstack(contours))
    # Pixels inside a lattice polygon ~ area + perimeter / 2 + 1 (Pick), so the hull is
    # counted in pixels like the blob (exact for axis-aligned rectangles).
    hull_px = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0
    solidity = min(a / hull_px, 1.0)
    if solidity < cfg.solidity_min:
        return None
    if cfg.centroid == "weighted":
        mw = weighted_moments(crop[py0:py1, px0:px1], lab, i, pad)
        m = mw if mw is not None else m
    c = (m["m10"] / m["m00"], m["m01"] / m["m00"])
    return _Measured(
        (c[0] + px0 + cx0, c[1] + py0 + cy0),
        (m["mu20"], m["mu11"], m["mu02"], m["m00"]),
        float(a),
        axis_ratio,
        solidity,
        (bx + cx0, by + cy0, bx + bw + cx0, by + bh + cy0),
    )
