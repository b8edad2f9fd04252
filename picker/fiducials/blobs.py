"""Red blobs: the two-band HSV threshold, connected components and shape filters.

:func:`extract_blobs` keeps the components of :func:`red_mask` whose area, equivalent
ellipse and solidity fit a fiducial square, each with a sub-pixel centroid.

Centroids: the default is a redness-weighted centroid (``blob.centroid = "weighted"``),
chosen by measurement on the sim's frames (anti-aliased squares, bilinear lens remap,
blur, noise; ``picker bench fiducials``, 200 frames, seeds 0 and 1): 0.078 px RMS against
ground truth, against 0.12 px for plain moments of the binary mask; within 150 px of the
image centre 0.04 px against 0.10 px. The weight is linear in how much of a pixel the tape
covers, so edge pixels count for what they cover instead of all or nothing. On a real
camera with gamma that linearity is only approximate; ``"binary"`` is kept as the
alternative. Neither corrects lens distortion: a distorted square's centroid is not the
image of its centre, which costs up to ~0.7 px in the sim camera's corners (r > 250 px).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from picker.fiducials.config import FiducialConfig

__all__ = ["Blob", "Roi", "extract_blobs", "red_mask"]

#: A region of interest ``(x0, y0, x1, y1)`` in pixels.
Roi = tuple[float, float, float, float]


@dataclass(frozen=True)
class Blob:
    """One red blob that passed the area, axis-ratio and solidity filters.

    Attributes:
        centroid_px: (2,) sub-pixel centre (x, y) in full-image pixels.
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
    mask |= cv2.inRange(hsv, (cfg.hue_high_min, s, v), (179, 255, 255))
    k = _kernel(cfg.open_px)
    if k is not None:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
    k = _kernel(cfg.close_px)
    if k is not None:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, k)
    return mask


def extract_blobs(image_bgr: np.ndarray, cfg: FiducialConfig, roi: Roi | None = None) -> list[Blob]:
    """Red blobs of plausible fiducial shape, with sub-pixel centroids.

    Blobs touching the image or ``roi`` border are dropped: a cut square's centroid is not
    the square's centre, and reporting it would be a guess.

    Args:
        image_bgr: H x W x 3 uint8.
        cfg: thresholds (:func:`load_config`).
        roi: (x0, y0, x1, y1) pixels to search, e.g. a detection box with a margin.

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
    mask = red_mask(crop, cfg)
    # GRANA with statistics: 0.43 ms against the default's 1.3 ms on a 640x480 mask (OpenCV
    # 5.1, one core); the labels are the same.
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask, 8, cv2.CV_32S, cv2.CCL_GRANA
    )
    if n <= 1:
        return []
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
    blobs = []
    pad = cfg.pad_px
    for i in np.flatnonzero(keep) + 1:
        bx, by, bw, bh, a = (int(v) for v in stats[i])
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
            continue
        contours, _ = cv2.findContours(own, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = cv2.convexHull(np.vstack(contours))
        # Pixels inside a lattice polygon ~ area + perimeter / 2 + 1 (Pick), so the hull is
        # counted in pixels like the blob (exact for axis-aligned rectangles).
        hull_px = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0
        solidity = min(a / hull_px, 1.0)
        if solidity < cfg.solidity_min:
            continue
        if cfg.centroid == "weighted":
            c = _weighted_centroid(crop[py0:py1, px0:px1], lab, i, pad, m)
        else:
            c = (m["m10"] / m["m00"], m["m01"] / m["m00"])
        blobs.append(
            Blob(
                centroid_px=np.array([c[0] + px0 + cx0, c[1] + py0 + cy0]),
                area_px=float(a),
                axis_ratio=axis_ratio,
                solidity=solidity,
                bbox=(bx + cx0, by + cy0, bx + bw + cx0, by + bh + cy0),
            )
        )
    return blobs


def _weighted_centroid(
    patch_bgr: np.ndarray, lab: np.ndarray, i: int, pad: int, m_bin: dict[str, float]
) -> tuple[float, float]:
    """Centroid of the blob and a ``pad`` px ring, weighted by background-subtracted redness.

    Redness R - G is a linear function of the pixel colour, so under linear mixing (the
    anti-aliased edge, lens resampling, blur) a pixel's redness is linear in the fraction
    of it the tape covers; normalised between the background level (the ring's mean) and
    the tape level (the mask's mean) it is that coverage. Pixels of other blobs are left
    out. Falls back to the binary moments if the contrast is too small to normalise.
    """
    red = cv2.subtract(patch_bgr[..., 2], patch_bgr[..., 1], dtype=cv2.CV_32F)
    own = (lab == i).view(np.uint8)
    # Only pixels within pad px of the mask: the box's far corners (for a turned square) are
    # wood whose grain, clipped at 0, would add weight unevenly.
    ring = (lab == 0).view(np.uint8)
    ring = cv2.dilate(own, _kernel(2 * pad + 1)) & ring if pad > 0 else ring & 0
    # Means, not medians: 3x cheaper, and the few edge pixels in the mask only lower the
    # tape level, which grows the weight by the same factor all round (no shift).
    fg = cv2.mean(red, own)[0]
    bg = cv2.mean(red, ring)[0] if ring.any() else 0.0
    if fg - bg < 20.0:
        return m_bin["m10"] / m_bin["m00"], m_bin["m01"] / m_bin["m00"]
    w = cv2.max(cv2.min((red - np.float32(bg)) * np.float32(1.0 / (fg - bg)), 1.0), 0.0)
    w *= own | ring  # other blobs' pixels weigh nothing
    m = cv2.moments(w)
    return m["m10"] / m["m00"], m["m01"] / m["m00"]
