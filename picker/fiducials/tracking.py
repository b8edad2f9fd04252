"""Corner tracking: keeps a block's four corner identities from frame to frame."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from picker.fiducials.blobs import Blob
from picker.fiducials.config import FiducialConfig

__all__ = ["CornerTracker", "TrackResult"]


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
        >>> from picker.fiducials import extract, extract_blobs, load_config
        >>> cfg = load_config()
        >>> img = np.full((200, 200, 3), 200, np.uint8)  # grey card, four 20 px red squares
        >>> for x, y in [(50, 50), (130, 50), (50, 130), (130, 130)]:
        ...     img[y : y + 20, x : x + 20] = (25, 20, 200)
        >>> tracker = CornerTracker(cfg, extract(img, cfg).corners_px)
        >>> r = tracker.update(extract_blobs(np.roll(img, 3, axis=1), cfg))  # 3 px right
        >>> r.ok, r.lost, r.corners_px[0]
        (True, [], array([62.5, 59.5]))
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
