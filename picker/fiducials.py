"""Red corner fiducials: blob extraction, grouping into a block's four corners, tracking.

Each block carries four red squares at its top-face corners (seed 003, section 3.3). One
control cycle runs::

    blobs = extract_blobs(image_bgr, cfg, roi)      # red blobs with sub-pixel centroids
    cands = group_squares(blobs, cfg, roi)          # 4-blob near-squares, best first
    tracker = CornerTracker(cfg, cands[0].corners_px)   # once, when a block is picked
    result = tracker.update(extract_blobs(next_image, cfg, roi))   # every frame after

Conventions: pixel coordinates are OpenCV's (pixel centres at integers, x right, y down);
points are rows (``N x 2``); a region of interest is ``(x0, y0, x1, y1)`` in pixels.

Corner order (:func:`order_corners`) is geometric, never raster order (seed 003 sorted by
image row, so the order changed as the block turned). Desired features s* must be ordered
with the same function; afterwards :class:`CornerTracker` keeps identities by distance, so
they survive any rotation that is gradual from frame to frame.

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

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from itertools import combinations
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from picker.errors import ConfigError
from picker.paths import data_path
from picker.tomlfile import read_toml

__all__ = [
    "Blob",
    "CornerTracker",
    "Corners",
    "FiducialConfig",
    "TrackResult",
    "extract",
    "extract_blobs",
    "group_squares",
    "load_config",
    "order_corners",
]

Roi = tuple[float, float, float, float]

# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FiducialConfig:
    """Thresholds for extraction, grouping and tracking (``calibration/fiducials.toml``).

    Each field's comment names its ``section.key`` in the file. Load with
    :func:`load_config`.
    """

    # [threshold]
    hue_low_max: int  # threshold.hue_low_max: red band 1 is hue [0, this]
    hue_high_min: int  # threshold.hue_high_min: red band 2 is hue [this, 179]
    sat_min: int  # threshold.sat_min
    val_min: int  # threshold.val_min
    # [morphology]
    open_px: int  # morphology.open_px: square kernel side, 1 = off
    close_px: int  # morphology.close_px
    # [blob]
    area_px: tuple[float, float]  # blob.area_px: [min, max] pixel count
    axis_ratio_min: float  # blob.axis_ratio_min: equivalent ellipse minor/major
    solidity_min: float  # blob.solidity_min
    centroid: Literal["weighted", "binary"]  # blob.centroid
    pad_px: int  # blob.pad_px: ring around the mask that the weighted centroid sees
    # [group]
    side_px: tuple[float, float]  # group.side_px: [min, max] adjacent-centre distance
    side_tolerance: float  # group.side_tolerance
    diagonal_tolerance: float  # group.diagonal_tolerance
    group_area_ratio_max: float  # group.area_ratio_max
    size_ratio: tuple[float, float]  # group.size_ratio: sqrt(area) / side
    # [track]
    max_jump_px: float  # track.max_jump_px
    track_area_ratio_max: float  # track.area_ratio_max

    def replace(self, **changes: Any) -> FiducialConfig:
        """A copy with some fields changed (for experiments and tests).

        Example:
            >>> cfg = load_config().replace(centroid="binary")
        """
        return dataclasses.replace(self, **changes)


# (section, key, field, kind, lo, hi): kind is int, float, pair, or a tuple of choices.
_SCHEMA: tuple[tuple[str, str, str, Any, float, float], ...] = (
    ("threshold", "hue_low_max", "hue_low_max", int, 0, 179),
    ("threshold", "hue_high_min", "hue_high_min", int, 0, 179),
    ("threshold", "sat_min", "sat_min", int, 0, 255),
    ("threshold", "val_min", "val_min", int, 0, 255),
    ("morphology", "open_px", "open_px", int, 1, 31),
    ("morphology", "close_px", "close_px", int, 1, 31),
    ("blob", "area_px", "area_px", "pair", 1, math.inf),
    ("blob", "axis_ratio_min", "axis_ratio_min", float, 0, 1),
    ("blob", "solidity_min", "solidity_min", float, 0, 1),
    ("blob", "centroid", "centroid", ("weighted", "binary"), 0, 0),
    ("blob", "pad_px", "pad_px", int, 0, 10),
    ("group", "side_px", "side_px", "pair", 1, math.inf),
    ("group", "side_tolerance", "side_tolerance", float, 0, 1),
    ("group", "diagonal_tolerance", "diagonal_tolerance", float, 0, 1),
    ("group", "area_ratio_max", "group_area_ratio_max", float, 1, math.inf),
    ("group", "size_ratio", "size_ratio", "pair", 0, 1),
    ("track", "max_jump_px", "max_jump_px", float, 0, math.inf),
    ("track", "area_ratio_max", "track_area_ratio_max", float, 1, math.inf),
)
assert {s[2] for s in _SCHEMA} == {f.name for f in fields(FiducialConfig)}


def _check_value(path: Path, key: str, v: Any, kind: Any, lo: float, hi: float) -> Any:
    if isinstance(kind, tuple):
        if v not in kind:
            raise ConfigError(path, f"expected one of {list(kind)}, got {v!r}", key=key)
        return v
    if kind == "pair":
        if not (
            isinstance(v, list)
            and len(v) == 2
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        ):
            raise ConfigError(path, f"expected [min, max], got {v!r}", key=key)
        a, b = float(v[0]), float(v[1])
        if not (lo <= a <= b <= hi):
            raise ConfigError(path, f"expected {lo:g} <= min <= max <= {hi:g}, got {v!r}", key=key)
        return a, b
    if isinstance(v, bool) or not isinstance(v, int | float) or (kind is int and v != int(v)):
        what = "an integer" if kind is int else "a number"
        raise ConfigError(path, f"expected {what}, got {v!r}", key=key)
    if not (lo <= v <= hi):
        raise ConfigError(path, f"must be in [{lo:g}, {hi:g}], got {v!r}", key=key)
    return int(v) if kind is int else float(v)


def load_config(path: str | Path | None = None) -> FiducialConfig:
    """Load and validate a fiducial config file (default ``calibration/fiducials.toml``).

    Every key is required and unknown keys are errors, so a typo cannot silently fall back
    to a default.

    Raises:
        ConfigError: naming the file, the ``section.key`` and the problem.

    Example:
        >>> cfg = load_config()
        >>> cfg.hue_low_max < cfg.hue_high_min
        True
    """
    path = Path(path) if path is not None else data_path("calibration", "fiducials.toml")
    doc = read_toml(path)
    known: dict[str, set[str]] = {}
    for section, key, *_ in _SCHEMA:
        known.setdefault(section, set()).add(key)
    for section, table in doc.items():
        if section not in known:
            raise ConfigError(path, f"unknown section; expected {sorted(known)}", key=section)
        if not isinstance(table, dict):
            raise ConfigError(path, f"expected a [{section}] table", key=section)
        for key in table:
            if key not in known[section]:
                raise ConfigError(
                    path, f"unknown key; expected {sorted(known[section])}", key=f"{section}.{key}"
                )
    values: dict[str, Any] = {}
    for section, key, name, kind, lo, hi in _SCHEMA:
        full = f"{section}.{key}"
        table = doc.get(section, {})
        if key not in table:
            raise ConfigError(path, "missing", key=full)
        values[name] = _check_value(path, full, table[key], kind, lo, hi)
    cfg = FiducialConfig(**values)
    if cfg.hue_low_max >= cfg.hue_high_min:
        raise ConfigError(
            path,
            f"the red bands overlap: hue_low_max {cfg.hue_low_max} >= hue_high_min "
            f"{cfg.hue_high_min}",
            key="threshold.hue_high_min",
        )
    return cfg


# --------------------------------------------------------------------------------------
# Blobs
# --------------------------------------------------------------------------------------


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
        >>> mask = red_mask(image, load_config())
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
        >>> blobs = extract_blobs(frame.image, load_config(), roi=(100, 80, 300, 260))
        >>> np.array([b.centroid_px for b in blobs]).shape
        (4, 2)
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


# --------------------------------------------------------------------------------------
# Corner order
# --------------------------------------------------------------------------------------


def order_corners(pts_4x2: np.ndarray) -> np.ndarray:
    """The four corners in canonical order: counter-clockwise on screen, top-left first.

    Angles are taken about the centroid as seen on screen (x right, y *up*, i.e. the
    angle of (x - cx, cy - y)). The first corner is the one in the top-left quadrant
    direction, angle in [90, 180) degrees; the rest follow counter-clockwise on screen:
    top-left, bottom-left, bottom-right, top-right for an upright square. Only geometry
    decides, never raster order, so two views of a block that differ by less than 45
    degrees of in-plane rotation order its corners the same way. Order the desired
    features s* with this same function. Near 45 degrees the first corner is ambiguous
    (two corners sit near the quadrant's edges); that is why tracking, not re-ordering,
    carries identities from frame to frame.

    Args:
        pts_4x2: 4 x 2 points (rows), any order.

    Returns:
        4 x 2, the same points reordered.

    Example:
        >>> order_corners(np.array([[10, 10], [0, 0], [10, 0], [0, 10]]))
        array([[ 0,  0],
               [ 0, 10],
               [10, 10],
               [10,  0]])
    """
    pts = np.asarray(pts_4x2)
    if pts.shape != (4, 2):
        raise ValueError(f"expected 4 x 2 points, got shape {pts.shape}")
    return pts[_corner_order(pts.astype(float))]


def _corner_order(pts: np.ndarray) -> np.ndarray:
    """Index array of :func:`order_corners` for ``... x 4 x 2`` points."""
    d = pts - pts.mean(axis=-2, keepdims=True)
    ang = np.arctan2(-d[..., 1], d[..., 0])  # on-screen angle: y up
    key = np.mod(ang - math.pi / 2, 2 * math.pi)  # 0 at 90 deg (up), CCW increasing
    return np.argsort(key, axis=-1, kind="stable")


# --------------------------------------------------------------------------------------
# Grouping
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Corners:
    """Four blobs forming one block's fiducial square.

    Attributes:
        corners_px: 4 x 2 centroids in :func:`order_corners` order.
        blob_indices: (4,) indices into the blob list given to :func:`group_squares`, in the
            same order.
        score: in [0, 1], 1 for a perfect square of equal blobs; 0 at the config's limits.
        side_px: mean distance between adjacent corners.
        area_px: mean blob area.
    """

    corners_px: np.ndarray
    blob_indices: np.ndarray
    score: float
    side_px: float
    area_px: float


def _inside(p: np.ndarray, roi: Roi) -> np.ndarray:
    return (p[:, 0] >= roi[0]) & (p[:, 0] <= roi[2]) & (p[:, 1] >= roi[1]) & (p[:, 1] <= roi[3])


def group_squares(
    blobs: Sequence[Blob], cfg: FiducialConfig, roi: Roi | None = None
) -> list[Corners]:
    """Groups of four blobs that form a near-square of plausible size, best first.

    A candidate must have: four sides within ``side_tolerance`` of their mean and the mean in
    ``side_px``; both diagonals within ``diagonal_tolerance`` of sqrt(2) x mean side; a
    convex outline; blob areas within ``area_ratio_max`` of each other; and blob size
    matching the square (``size_ratio`` = sqrt(area) / side), which rejects quadrilaterals
    made of fiducials from two neighbouring blocks. Candidates are scored by how far they
    are from a perfect square. With a ``roi`` they are ranked by score x (1 - offset / 2),
    where offset is the distance from the square's centre to the roi's centre over the
    roi's half-diagonal: a detection box is centred on its block, and a neighbour that the
    box's margin takes in sits off-centre, however square it is. A candidate sharing a blob
    with a better-ranked one is dropped, so the list holds one entry per block in view.

    Args:
        blobs: from :func:`extract_blobs`.
        cfg: thresholds.
        roi: (x0, y0, x1, y1): only blobs whose centroid lies inside are used.

    Returns:
        Disjoint candidates, best first (empty if none qualifies).

    Example:
        >>> best = group_squares(extract_blobs(image, cfg), cfg)[0]
        >>> best.corners_px.shape
        (4, 2)
    """
    if len(blobs) < 4:
        return []
    P = np.array([b.centroid_px for b in blobs], float)
    A = np.array([b.area_px for b in blobs], float)
    idx = np.arange(len(blobs))
    if roi is not None:
        idx = idx[_inside(P, roi)]
    if len(idx) < 4:
        return []
    Pi, Ai = P[idx], A[idx]
    dist = np.linalg.norm(Pi[:, None, :] - Pi[None, :, :], axis=-1)
    # Pairs that could be a side or a diagonal of one block's square.
    lo = cfg.side_px[0] * (1 - cfg.side_tolerance)
    hi = cfg.side_px[1] * (1 + cfg.side_tolerance) * math.sqrt(2) * (1 + cfg.diagonal_tolerance)
    size = np.sqrt(Ai)
    r_lo = cfg.size_ratio[0] / ((1 + cfg.side_tolerance) * math.sqrt(2))
    r_hi = cfg.size_ratio[1] / (1 - cfg.side_tolerance)
    s_mean = 0.5 * (size[:, None] + size[None, :])
    area_ok = np.maximum(Ai[:, None], Ai[None, :]) <= cfg.group_area_ratio_max * np.minimum(
        Ai[:, None], Ai[None, :]
    )
    with np.errstate(divide="ignore"):
        ratio = s_mean / dist
    near = (dist >= lo) & (dist <= hi) & area_ok & (ratio >= r_lo) & (ratio <= r_hi)
    quads = []
    for a in range(len(idx)):
        nb = np.flatnonzero(near[a, a + 1 :]) + a + 1
        if len(nb) < 3:
            continue
        for b, c, d in combinations(nb, 3):
            if near[b, c] and near[b, d] and near[c, d]:
                quads.append((a, b, c, d))
    if not quads:
        return []
    Q = np.array(quads)
    pts = Pi[Q]  # C x 4 x 2
    order = _corner_order(pts)
    Q = np.take_along_axis(Q, order, axis=1)
    pts = np.take_along_axis(pts, order[..., None], axis=1)
    nxt = np.roll(pts, -1, axis=1)
    sides = np.linalg.norm(nxt - pts, axis=-1)  # C x 4
    diags = np.linalg.norm(pts[:, 2:] - pts[:, :2], axis=-1)  # C x 2
    s = sides.mean(axis=1)
    side_dev = np.abs(sides - s[:, None]).max(axis=1) / s
    diag_dev = np.abs(diags - math.sqrt(2) * s[:, None]).max(axis=1) / (math.sqrt(2) * s)
    edge = nxt - pts
    cross = (
        edge[..., 0] * np.roll(edge, -1, axis=1)[..., 1]
        - edge[..., 1] * np.roll(edge, -1, axis=1)[..., 0]
    )
    convex = (cross > 0).all(axis=1) | (cross < 0).all(axis=1)
    areas = Ai[Q]
    area_ratio = areas.max(axis=1) / areas.min(axis=1)
    size_ratio = np.sqrt(areas.mean(axis=1)) / s
    ok = (
        convex
        & (s >= cfg.side_px[0])
        & (s <= cfg.side_px[1])
        & (side_dev <= cfg.side_tolerance)
        & (diag_dev <= cfg.diagonal_tolerance)
        & (area_ratio <= cfg.group_area_ratio_max)
        & (size_ratio >= cfg.size_ratio[0])
        & (size_ratio <= cfg.size_ratio[1])
    )
    if not ok.any():
        return []
    # Each term is 0 for a perfect square of equal blobs and 1 at its config limit.
    cost = (
        side_dev / max(cfg.side_tolerance, 1e-9)
        + diag_dev / max(cfg.diagonal_tolerance, 1e-9)
        + np.log(area_ratio) / max(math.log(cfg.group_area_ratio_max), 1e-9)
    ) / 3.0
    score = np.clip(1.0 - cost, 0.0, 1.0)
    rank = score.copy()
    if roi is not None:
        centre = np.array([roi[0] + roi[2], roi[1] + roi[3]]) / 2
        half_diag = max(math.hypot(roi[2] - roi[0], roi[3] - roi[1]) / 2, 1e-9)
        offset = np.linalg.norm(pts.mean(axis=1) - centre, axis=1) / half_diag
        rank *= 1.0 - 0.5 * np.minimum(offset, 1.0)
    out: list[Corners] = []
    used: set[int] = set()
    for k in sorted(np.flatnonzero(ok), key=lambda k: -rank[k]):
        members = idx[Q[k]]
        if used.intersection(members.tolist()):
            continue
        used.update(members.tolist())
        out.append(
            Corners(
                corners_px=P[members].copy(),
                blob_indices=members,
                score=float(score[k]),
                side_px=float(s[k]),
                area_px=float(areas[k].mean()),
            )
        )
    return out


def extract(image_bgr: np.ndarray, cfg: FiducialConfig, roi: Roi | None = None) -> Corners | None:
    """The best-scoring block square in ``roi`` (or the image), or None.

    Example:
        >>> c = extract(frame.image, cfg, roi=detection.box_px)
    """
    cands = group_squares(extract_blobs(image_bgr, cfg, roi), cfg, roi)
    return cands[0] if cands else None


# --------------------------------------------------------------------------------------
# Tracking
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrackResult:
    """One frame's tracked corners.

    Attributes:
        corners_px: 4 x 2 in the tracker's fixed identity order; nan rows for lost corners.
        lost: indices (0..3) of corners with no blob this frame (covered, out of view, cut).
        extra: blobs inside the tracked square's neighbourhood (its outline grown by
            ``max_jump_px``) that were not assigned to a corner.
        ok: all four corners were found (extra blobs do not clear it: they were not used).
    """

    corners_px: np.ndarray
    lost: list[int] = field(default_factory=list)
    extra: int = 0
    ok: bool = True


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity dst ~ s R src + t (Umeyama) for N x 2 rows, N >= 2."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    var = (a**2).sum()
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(U @ Vt)) or 1.0
    E = np.diag([1.0, d])
    R = U @ E @ Vt
    s = float((S * np.diag(E)).sum() / var) if var > 0 else 1.0
    return s, R, mu_d - s * R @ mu_s


class CornerTracker:
    """Keeps the four corners' identities from frame to frame by assignment on distance.

    Each update predicts where every corner should be (its last position plus its last
    frame-to-frame motion; a lost corner follows the others through a similarity fitted to
    the last complete square), then solves the blob-to-corner assignment with
    :func:`scipy.optimize.linear_sum_assignment` on distance, gated by ``max_jump_px`` and by
    blob area. Corners without a blob inside the gate are reported lost, never filled in.

    Example:
        >>> tracker = CornerTracker(cfg, group_squares(blobs, cfg)[0].corners_px)
        >>> r = tracker.update(extract_blobs(next_image, cfg, roi))
        >>> r.ok, r.lost
        (True, [])
    """

    def __init__(
        self,
        cfg: FiducialConfig,
        corners_px: np.ndarray | None = None,
        area_px: float | None = None,
    ) -> None:
        self.cfg = cfg
        self._pos: np.ndarray | None = None  # 4 x 2 last estimate (measured or predicted)
        self._vel = np.zeros((4, 2))
        self._ref: np.ndarray | None = None  # last complete square, 4 x 2
        self._area: np.ndarray | None = None  # (4,) last blob area per corner
        if corners_px is not None:
            self.reset(corners_px, area_px)

    def reset(self, corners_px: np.ndarray, area_px: float | np.ndarray | None = None) -> None:
        """Start tracking these 4 x 2 corners; their row order becomes the identities."""
        c = np.asarray(corners_px, float)
        if c.shape != (4, 2) or not np.isfinite(c).all():
            raise ValueError(f"expected 4 x 2 finite corners, got {c.shape}")
        self._pos = c.copy()
        self._ref = c.copy()
        self._vel = np.zeros((4, 2))
        self._area = None if area_px is None else np.broadcast_to(area_px, (4,)).astype(float)

    @property
    def predicted_px(self) -> np.ndarray:
        """4 x 2: where the next update will look for each corner."""
        if self._pos is None:
            raise RuntimeError("CornerTracker.update() before reset(): no corners to track")
        return self._pos + self._vel

    def update(self, blobs: Sequence[Blob]) -> TrackResult:
        """Assign this frame's blobs to the four corners.

        Args:
            blobs: this frame's blobs (from the ROI or the whole image; blobs far from the
                block are neither assigned nor counted as extra).
        """
        pred = self.predicted_px
        gate = self.cfg.max_jump_px
        P = np.array([b.centroid_px for b in blobs], float).reshape(-1, 2)
        A = np.array([b.area_px for b in blobs], float)
        corners = np.full((4, 2), np.nan)
        match = np.full(4, -1)  # blob index per corner
        if len(P):
            dist = np.linalg.norm(pred[:, None, :] - P[None, :, :], axis=-1)
            allowed = dist <= gate
            if self._area is not None:
                r = A[None, :] / self._area[:, None]
                amax = self.cfg.track_area_ratio_max
                allowed &= (r <= amax) & (r >= 1.0 / amax)
            # Forbidden pairs get a cost no allowed set can beat, then are discarded.
            rows, cols = linear_sum_assignment(np.where(allowed, dist, 1e6 + gate))
            ok_pairs = allowed[rows, cols]
            match[rows[ok_pairs]] = cols[ok_pairs]
        matched = match >= 0
        corners[matched] = P[match[matched]]
        lost = [int(k) for k in np.flatnonzero(~matched)]
        unassigned = np.setdiff1d(np.arange(len(P)), match[matched])
        extra = 0
        if len(unassigned):
            hull = cv2.convexHull(pred.astype(np.float32))
            for p in P[unassigned]:
                if cv2.pointPolygonTest(hull, (float(p[0]), float(p[1])), True) >= -gate:
                    extra += 1
        self._advance(corners, matched)
        if matched.any():
            if self._area is None:
                self._area = np.full(4, float(A[match[matched]].mean()))
            self._area[matched] = A[match[matched]]
        return TrackResult(corners_px=corners, lost=lost, extra=extra, ok=not lost)

    def _advance(self, corners: np.ndarray, matched: np.ndarray) -> None:
        """Update positions and velocities; lost corners follow the found ones."""
        assert self._pos is not None and self._ref is not None
        prev = self._pos
        new = prev + self._vel
        if matched.sum() >= 2:
            # The square moves (nearly) rigidly in the image: carry lost corners with it.
            s, R, t = _similarity(self._ref[matched], corners[matched])
            new = (s * (R @ self._ref.T)).T + t
        new[matched] = corners[matched]
        # Constant-velocity prediction only from complete frames; a partial frame's motion
        # is partly the fit's.
        self._vel = new - prev if matched.all() else np.zeros((4, 2))
        self._pos = new
        if matched.all():
            self._ref = new.copy()
