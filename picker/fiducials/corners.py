"""A block's four fiducials: canonical corner order and grouping blobs into squares.

Corner order (:func:`order_corners`) is geometric, never raster order (seed 003 sorted by
image row, so the order changed as the block turned). Desired features s* must be ordered
with the same function; afterwards :class:`~picker.fiducials.tracking.CornerTracker` keeps
identities by distance, so they survive any rotation that is gradual from frame to frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from picker.camera import CameraModel
from picker.fiducials.blobs import Blob, Roi, extract_blobs
from picker.fiducials.config import FiducialConfig

__all__ = ["Corners", "extract", "find_squares", "group_squares", "order_corners"]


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
        >>> from picker.fiducials import load_config
        >>> cfg = load_config()
        >>> img = np.full((200, 200, 3), 200, np.uint8)  # grey card, four 20 px red squares
        >>> for x, y in [(50, 50), (130, 50), (50, 130), (130, 130)]:
        ...     img[y : y + 20, x : x + 20] = (25, 20, 200)
        >>> best = group_squares(extract_blobs(img, cfg), cfg)[0]
        >>> best.corners_px  # top-left first, counter-clockwise on screen
        array([[ 59.5,  59.5],
               [ 59.5, 139.5],
               [139.5, 139.5],
               [139.5,  59.5]])
        >>> best.side_px, best.score
        (80.0, 1.0)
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
    quads = _quads(_near_pairs(Pi, Ai, cfg))
    if not quads:
        return []
    m = _measure(Pi, Ai, np.array(quads))
    ok = _qualifies(m, cfg)
    if not ok.any():
        return []
    score = _score(m, cfg)
    rank = score.copy()
    if roi is not None:
        centre = np.array([roi[0] + roi[2], roi[1] + roi[3]]) / 2
        half_diag = max(math.hypot(roi[2] - roi[0], roi[3] - roi[1]) / 2, 1e-9)
        offset = np.linalg.norm(m.pts.mean(axis=1) - centre, axis=1) / half_diag
        rank *= 1.0 - 0.5 * np.minimum(offset, 1.0)
    out: list[Corners] = []
    used: set[int] = set()
    for k in sorted(np.flatnonzero(ok), key=lambda k: -rank[k]):
        members = idx[m.Q[k]]
        if used.intersection(members.tolist()):
            continue
        used.update(members.tolist())
        out.append(
            Corners(
                corners_px=P[members].copy(),
                blob_indices=members,
                score=float(score[k]),
                side_px=float(m.s[k]),
                area_px=float(m.areas[k].mean()),
            )
        )
    return out


def _near_pairs(Pi: np.ndarray, Ai: np.ndarray, cfg: FiducialConfig) -> np.ndarray:
    """N x N: pairs of blobs that could be a side or a diagonal of one block's square."""
    dist = np.linalg.norm(Pi[:, None, :] - Pi[None, :, :], axis=-1)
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
    return (dist >= lo) & (dist <= hi) & area_ok & (ratio >= r_lo) & (ratio <= r_hi)


def _quads(near: np.ndarray) -> list[tuple[int | np.integer, ...]]:
    """Index quadruples (a < b < c < d) whose six pairs are all ``near``."""
    quads: list[tuple[int | np.integer, ...]] = []
    for a in range(len(near)):
        nb = np.flatnonzero(near[a, a + 1 :]) + a + 1
        if len(nb) < 3:
            continue
        for b, c, d in combinations(nb, 3):
            if near[b, c] and near[b, d] and near[c, d]:
                quads.append((a, b, c, d))
    return quads


@dataclass(frozen=True)
class _Quads:
    """Candidate quadrilaterals (C of them) in :func:`order_corners` order, measured."""

    Q: np.ndarray  # C x 4 indices into the blobs considered
    pts: np.ndarray  # C x 4 x 2 corners
    s: np.ndarray  # (C,) mean side [px]
    side_dev: np.ndarray  # (C,) largest side deviation / mean side
    diag_dev: np.ndarray  # (C,) largest diagonal deviation / (sqrt(2) x mean side)
    convex: np.ndarray  # (C,) bool
    areas: np.ndarray  # C x 4 blob areas
    area_ratio: np.ndarray  # (C,) largest / smallest blob area
    size_ratio: np.ndarray  # (C,) sqrt(mean blob area) / mean side


def _measure(Pi: np.ndarray, Ai: np.ndarray, Q: np.ndarray) -> _Quads:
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
    return _Quads(Q, pts, s, side_dev, diag_dev, convex, areas, area_ratio, size_ratio)


def _qualifies(m: _Quads, cfg: FiducialConfig) -> np.ndarray:
    return (
        m.convex
        & (m.s >= cfg.side_px[0])
        & (m.s <= cfg.side_px[1])
        & (m.side_dev <= cfg.side_tolerance)
        & (m.diag_dev <= cfg.diagonal_tolerance)
        & (m.area_ratio <= cfg.group_area_ratio_max)
        & (m.size_ratio >= cfg.size_ratio[0])
        & (m.size_ratio <= cfg.size_ratio[1])
    )


def _score(m: _Quads, cfg: FiducialConfig) -> np.ndarray:
    """In [0, 1]: each term is 0 for a perfect square of equal blobs, 1 at its limit."""
    cost = (
        m.side_dev / max(cfg.side_tolerance, 1e-9)
        + m.diag_dev / max(cfg.diagonal_tolerance, 1e-9)
        + np.log(m.area_ratio) / max(math.log(cfg.group_area_ratio_max), 1e-9)
    ) / 3.0
    return np.clip(1.0 - cost, 0.0, 1.0)


def find_squares(
    image_bgr: np.ndarray, cfg: FiducialConfig, camera: CameraModel, roi: Roi | None = None
) -> list[Corners]:
    """Every block's fiducial square in ``image_bgr`` (or in ``roi``), best first.

    The one way to find squares whose corners become geometry (a block's pose by IPPE, its
    table position, a grasp pose): the survey, the alignment's acquisition and the
    look-closer view all call it. Policy: centroids are always corrected for the lens's
    distortion through ``camera`` (:func:`~picker.fiducials.centroids.undistort_centroids`),
    because a square found anywhere in the frame is turned into a pose and a distorted
    blob's pixel centroid is not the image of its centre (about 0.7 px off at the sim
    camera's corners). The alignment loop's frame-to-frame tracking is not square finding:
    it measures ROI blobs under its own, measured setting (``AlignConfig.undistort_centroids``).

    Args:
        image_bgr: H x W x 3 uint8 frame.
        cfg: extraction and grouping thresholds.
        camera: the frame's camera model (the controller's belief of the intrinsics).
        roi: (x0, y0, x1, y1) px: only blobs inside are used, and squares are ranked by
            closeness to its centre too (see :func:`group_squares`).

    Returns:
        Disjoint squares, best first (empty if none qualifies).

    Example:
        >>> from picker.camera import sim_camera
        >>> from picker.fiducials import load_config
        >>> img = np.full((480, 640, 3), 200, np.uint8)  # grey card, four 20 px red squares
        >>> for x, y in [(270, 190), (350, 190), (270, 270), (350, 270)]:
        ...     img[y : y + 20, x : x + 20] = (25, 20, 200)
        >>> [round(sq.side_px, 1) for sq in find_squares(img, load_config(), sim_camera())]
        [80.0]
    """
    return group_squares(extract_blobs(image_bgr, cfg, roi, camera), cfg, roi)


def extract(
    image_bgr: np.ndarray,
    cfg: FiducialConfig,
    roi: Roi | None = None,
    camera: CameraModel | None = None,
) -> Corners | None:
    """The best-scoring block square in ``roi`` (or the image), or None.

    ``camera``: the image's camera model, for distortion-corrected centroids (see
    :func:`~picker.fiducials.blobs.extract_blobs`); None keeps the pixel centroids.

    Example:
        >>> from picker.fiducials import load_config
        >>> img = np.full((200, 200, 3), 200, np.uint8)  # grey card, four 20 px red squares
        >>> for x, y in [(50, 50), (130, 50), (50, 130), (130, 130)]:
        ...     img[y : y + 20, x : x + 20] = (25, 20, 200)
        >>> extract(img, load_config(), roi=(20, 20, 180, 180)).side_px
        80.0
    """
    cands = group_squares(extract_blobs(image_bgr, cfg, roi, camera), cfg, roi)
    return cands[0] if cands else None
