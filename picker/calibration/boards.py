"""Calibration boards: geometry, detection with sub-pixel refinement, and drawing polygons.

Board frame: on the board's face, x along the rows (the longer ``cols`` direction), y along
the columns, z into the board (so a camera looking at the board's face sees x right, y down
when it is upright). Units are metres.

* Chessboard ``cols x rows`` *inner* corners (e.g. 9x6): corner ``k = j * cols + i`` sits at
  ``(i * square, j * square, 0)``. Square ``(r, c)`` with ``r in 0..rows`` and
  ``c in 0..cols`` spans ``x in [(c - 1) s, c s]``, ``y in [(r - 1) s, r s]`` and is black when
  ``r + c`` is even, so the square diagonally outside corner 0 is black. Detections are put
  into this canonical order (OpenCV may start from any of the four grid corners).
* ChArUco ``cols x rows`` *squares* (e.g. 7x5, 6x4 = 24 inner corners): OpenCV's
  ``cv2.aruco.CharucoBoard`` geometry (origin at the board's outer corner), corners
  identified by id, so partial views work.

Usage (an illustration, not run)::

        board = Board.chessboard(9, 6, 0.025)
        det = detect(board, gray)  # None when the pattern is not found
        det.corners_px.shape, det.object_points.shape
        ((54, 2), (54, 3))
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import cv2
import numpy as np

from picker.errors import PickerError

__all__ = ["Board", "BoardError", "BoardDetection", "detect", "edge_width_px", "parse_size"]

#: A board's square must lie within these [m]: outside, the size was given in other units
#: (25 for 25 mm makes 25 m squares, and hand-eye translations 1000 times too long).
MIN_SQUARE_M = 0.001
MAX_SQUARE_M = 0.5

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)


class BoardError(PickerError):
    """A board description is invalid (size, square, marker, dictionary)."""


def parse_size(text: str) -> tuple[int, int]:
    """``"9x6"`` -> ``(9, 6)``.

    Raises:
        BoardError: not two positive integers joined by ``x``.
    """
    parts = text.lower().split("x")
    try:
        cols, rows = (int(p) for p in parts)
    except ValueError:
        raise BoardError(f"board size {text!r}: expected COLSxROWS, e.g. 9x6") from None
    if cols < 2 or rows < 2:
        raise BoardError(f"board size {text!r}: both counts must be at least 2")
    return cols, rows


@dataclass(frozen=True)
class BoardDetection:
    """A board found in one image.

    Attributes:
        corners_px: N x 2 sub-pixel corner positions (distorted pixels).
        object_points: N x 3 the same corners in the board frame [m].
        ids: (N,) corner indices on the board (all of them for a chessboard).
        method: which detector found them ("classic", "sb" or "charuco").
        straightness_px: RMS deviation of the corners from cubic curves fitted along each
            row and column [px]; small for accurate corners whatever the lens distortion.
    """

    corners_px: np.ndarray
    object_points: np.ndarray
    ids: np.ndarray
    method: str
    straightness_px: float


@dataclass(frozen=True)
class Board:
    """A chessboard or ChArUco board.

    Args:
        kind: "chessboard" or "charuco".
        cols: inner corners along x (chessboard) or squares along x (ChArUco).
        rows: inner corners along y (chessboard) or squares along y (ChArUco).
        square: side of one square [m].
        marker: side of an ArUco marker [m] (ChArUco only).
        dictionary: ArUco dictionary name, e.g. "DICT_4X4_50" (ChArUco only).
    """

    kind: Literal["chessboard", "charuco"]
    cols: int
    rows: int
    square: float
    marker: float = 0.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if self.kind not in ("chessboard", "charuco"):
            raise BoardError(f"unknown pattern {self.kind!r}: expected chessboard or charuco")
        if self.cols < 2 or self.rows < 2:
            raise BoardError(f"board {self.cols}x{self.rows}: both counts must be at least 2")
        if not self.square > 0:
            raise BoardError(f"square size must be positive, got {self.square} m")
        if not MIN_SQUARE_M <= self.square <= MAX_SQUARE_M:
            raise BoardError(
                f"square size {self.square:g} m is no printed board's (between "
                f"{MIN_SQUARE_M * 1e3:g} mm and {MAX_SQUARE_M:g} m): sizes are in metres, "
                "a 25 mm square is 0.025"
            )
        if self.kind == "charuco":
            if not 0 < self.marker < self.square:
                raise BoardError(
                    f"ChArUco marker size {self.marker} m must be positive and smaller than "
                    f"the square {self.square} m"
                )
            if not hasattr(cv2.aruco, self.dictionary):
                raise BoardError(f"unknown ArUco dictionary {self.dictionary!r}")
            if self.n_markers > self._aruco_dict.bytesList.shape[0]:
                raise BoardError(
                    f"a {self.cols}x{self.rows} ChArUco board needs {self.n_markers} markers; "
                    f"{self.dictionary} has only {self._aruco_dict.bytesList.shape[0]}"
                )

    @staticmethod
    def chessboard(cols: int, rows: int, square: float) -> Board:
        """A chessboard of ``cols x rows`` inner corners."""
        return Board("chessboard", cols, rows, square)

    @staticmethod
    def charuco(
        cols: int, rows: int, square: float, marker: float, dictionary: str = "DICT_4X4_50"
    ) -> Board:
        """A ChArUco board of ``cols x rows`` squares."""
        return Board("charuco", cols, rows, square, marker, dictionary)

    def describe(self) -> str:
        """One line, e.g. ``chessboard 9x6, 25.0 mm squares``."""
        s = f"{self.kind} {self.cols}x{self.rows}, {self.square * 1e3:.1f} mm squares"
        if self.kind == "charuco":
            s += f", {self.marker * 1e3:.1f} mm {self.dictionary} markers"
        return s

    # -- geometry -------------------------------------------------------------------------

    @property
    def n_markers(self) -> int:
        return (self.cols * self.rows) // 2

    @cached_property
    def _aruco_dict(self) -> cv2.aruco.Dictionary:
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    @cached_property
    def charuco_board(self) -> cv2.aruco.CharucoBoard:
        """OpenCV's board object (ChArUco only)."""
        return cv2.aruco.CharucoBoard(
            (self.cols, self.rows), self.square, self.marker, self._aruco_dict
        )

    @cached_property
    def charuco_detector(self) -> cv2.aruco.CharucoDetector:
        """OpenCV's ChArUco detector for this board, made once (ChArUco only)."""
        return cv2.aruco.CharucoDetector(self.charuco_board, cv2.aruco.CharucoParameters())

    @cached_property
    def corner_points(self) -> np.ndarray:
        """Every corner the board can show, in the board frame, N x 3 [m] (row = corner id)."""
        if self.kind == "chessboard":
            j, i = np.mgrid[0 : self.rows, 0 : self.cols]
            pts = np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size)]) * self.square
            pts[:, 2] = 0.0
            return pts
        return np.asarray(self.charuco_board.getChessboardCorners(), np.float64).reshape(-1, 3)

    @property
    def pattern_size(self) -> tuple[int, int]:
        """Inner corners ``(cols, rows)`` as OpenCV's chessboard functions take it."""
        if self.kind == "chessboard":
            return self.cols, self.rows
        return self.cols - 1, self.rows - 1

    def extent(self) -> tuple[float, float, float, float]:
        """The board's printed area ``(x0, y0, x1, y1)`` in the board frame, with a white
        margin of one square around the pattern [m]."""
        s = self.square
        if self.kind == "chessboard":
            return -2 * s, -2 * s, (self.cols + 1) * s, (self.rows + 1) * s
        return -s, -s, (self.cols + 1) * s, (self.rows + 1) * s

    def black_polygons(self) -> list[np.ndarray]:
        """The board's black areas as convex polygons (each K x 2, board frame [m]).

        Drawn over a white :meth:`extent`, they make the board (the simulator's renderer
        uses them).
        """
        s = self.square
        polys: list[np.ndarray] = []

        def rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
            return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])

        if self.kind == "chessboard":
            for r in range(self.rows + 1):
                for c in range(self.cols + 1):
                    if (r + c) % 2 == 0:
                        polys.append(rect((c - 1) * s, (r - 1) * s, c * s, r * s))
            return polys
        board = self.charuco_board
        markers = [np.asarray(m, np.float64).reshape(4, 3)[:, :2] for m in board.getObjPoints()]
        centres = np.array([m.mean(axis=0) for m in markers])
        for r in range(self.rows):
            for c in range(self.cols):
                inside = (np.floor(centres[:, 0] / s) == c) & (np.floor(centres[:, 1] / s) == r)
                if not inside.any():
                    polys.append(rect(c * s, r * s, (c + 1) * s, (r + 1) * s))
        n = self._aruco_dict.markerSize
        for marker_id, quad in zip(np.asarray(board.getIds()).ravel(), markers, strict=True):
            bits = cv2.aruco.Dictionary_getBitsFromByteList(  # type: ignore[attr-defined]
                self._aruco_dict.bytesList[int(marker_id)].reshape(1, -1, 4), n
            )
            cells = np.zeros((n + 2, n + 2), np.uint8)  # 1 = black, with a 1-bit black border
            cells[:] = 1
            cells[1:-1, 1:-1] = bits == 0
            o, ex, ey = quad[0], (quad[1] - quad[0]) / (n + 2), (quad[3] - quad[0]) / (n + 2)
            for rr in range(n + 2):
                cc = 0
                while cc < n + 2:  # merge runs of black cells in a row into one rectangle
                    if not cells[rr, cc]:
                        cc += 1
                        continue
                    start = cc
                    while cc < n + 2 and cells[rr, cc]:
                        cc += 1
                    p0 = o + start * ex + rr * ey
                    polys.append(
                        np.array([p0, o + cc * ex + rr * ey, o + cc * ex + (rr + 1) * ey, p0 + ey])
                    )
        return polys


# -------------------------------------------------------------------------------------------
# Detection


def _straightness(grid: np.ndarray) -> float:
    """RMS residual [px] of cubic fits along each row and column of an R x C x 2 grid."""
    res: list[np.ndarray] = []
    for lines in (grid, grid.transpose(1, 0, 2)):
        for line in lines:
            n = len(line)
            if n < 5:
                continue
            t = np.arange(n, dtype=np.float64)
            V = np.vander(t, 4)
            coef, *_ = np.linalg.lstsq(V, line, rcond=None)
            res.append((line - V @ coef).ravel())
    if not res:
        return 0.0
    r = np.concatenate(res)
    return float(np.sqrt(np.mean(r * r)))


def _canonical_grid(gray: np.ndarray, grid: np.ndarray) -> np.ndarray | None:
    """Reorder a rows x cols x 2 corner grid so that x runs along rows, y along columns with
    the board's z pointing away from the camera, and the square outside corner 0 is black."""
    candidates = (grid, grid[::-1, ::-1], grid[::-1, :], grid[:, ::-1])
    h, w = gray.shape[:2]
    for g in candidates:
        ex, ey = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
        if ex[0] * ey[1] - ex[1] * ey[0] <= 0:
            continue
        outer = g[0, 0] - 0.5 * ex - 0.5 * ey  # the black square diagonally outside corner 0
        side = g[0, 0] + 0.5 * ex - 0.5 * ey  # its white neighbour along the row
        vals = []
        for p in (outer, side):
            x, y = int(round(p[0])), int(round(p[1]))
            if not (1 <= x < w - 1 and 1 <= y < h - 1):
                vals.append(np.nan)
                continue
            vals.append(float(gray[y - 1 : y + 2, x - 1 : x + 2].mean()))
        if np.isfinite(vals).all() and vals[0] < vals[1]:
            return g
    return None


def _detect_chessboard(board: Board, gray: np.ndarray) -> BoardDetection | None:
    size = board.pattern_size
    found: list[tuple[str, np.ndarray]] = []
    ok, c = cv2.findChessboardCornersSB(
        gray, size, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    )
    if ok:
        found.append(("sb", c.reshape(-1, 2).astype(np.float32)))
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, c = cv2.findChessboardCorners(gray, size, flags=flags | cv2.CALIB_CB_FAST_CHECK)
    if ok:
        c = c.reshape(-1, 1, 2).astype(np.float32)
        # Window: a third of the smallest corner spacing, at least 2 px, at most 11.
        g0 = c.reshape(size[1], size[0], 2)
        d = min(
            np.linalg.norm(np.diff(g0, axis=1), axis=2).min(),
            np.linalg.norm(np.diff(g0, axis=0), axis=2).min(),
        )
        win = int(np.clip(d / 3, 2, 11))
        cv2.cornerSubPix(gray, c, (win, win), (-1, -1), _SUBPIX_CRITERIA)
        found.append(("classic", c.reshape(-1, 2)))
    best: BoardDetection | None = None
    for method, pts in found:
        grid = _canonical_grid(gray, pts.reshape(size[1], size[0], 2).astype(np.float64))
        if grid is None:
            continue
        det = BoardDetection(
            corners_px=grid.reshape(-1, 2),
            object_points=board.corner_points,
            ids=np.arange(size[0] * size[1]),
            method=method,
            straightness_px=_straightness(grid),
        )
        if best is None or det.straightness_px < best.straightness_px:
            best = det
    return best


def _detect_charuco(board: Board, gray: np.ndarray, min_corners: int) -> BoardDetection | None:
    corners, ids, _, _ = board.charuco_detector.detectBoard(gray)
    if ids is None or len(ids) < min_corners:
        return None
    pts = np.asarray(corners, np.float32).reshape(-1, 1, 2)
    cv2.cornerSubPix(gray, pts, (5, 5), (-1, -1), _SUBPIX_CRITERIA)
    ids = np.asarray(ids).ravel().astype(int)
    order = np.argsort(ids)
    ids, corners = ids[order], pts.reshape(-1, 2)[order].astype(np.float64)
    # Straightness on the rows that are complete enough to fit.
    nc = board.cols - 1
    res = []
    for r in range(board.rows - 1):
        sel = ids // nc == r
        if sel.sum() >= 5:
            res.append(_straightness(corners[sel][None]))
    return BoardDetection(
        corners_px=corners,
        object_points=board.corner_points[ids],
        ids=ids,
        method="charuco",
        straightness_px=float(np.mean(res)) if res else 0.0,
    )


def detect(board: Board, image: np.ndarray, min_corners: int = 6) -> BoardDetection | None:
    """Find the board in an image, with sub-pixel corners.

    For a chessboard both OpenCV detectors run (``findChessboardCornersSB`` and the classic
    ``findChessboardCorners`` + ``cornerSubPix``); the one whose corners lie on smoother
    rows and columns (smaller :attr:`BoardDetection.straightness_px`) is kept.

    Args:
        board: what to look for.
        image: BGR or grey uint8 image.
        min_corners: ChArUco: fewest corners that count as a detection.

    Returns:
        The detection, or None when the board is not found.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if board.kind == "chessboard":
        return _detect_chessboard(board, gray)
    return _detect_charuco(board, gray, min_corners)


def edge_width_px(image: np.ndarray, det: BoardDetection) -> float:
    """How blurred the board looks: edge width [px] = contrast / steepest gradient.

    Over the corners' convex hull, ``(p95 - p5 of intensity) / (p99.5 of |grad I|)``. A step
    blurred by a Gaussian of sigma px measures about ``2.5 sigma``; a sharp 640x480 rendering
    about 2, the same with sigma = 1 about 3, sigma = 2 about 5.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    g = gray.astype(np.float32)
    hull = cv2.convexHull(det.corners_px.astype(np.float32)).astype(np.int32)
    mask = np.zeros(g.shape, np.uint8)
    cv2.fillConvexPoly(mask, hull, 1)
    sel = mask > 0
    if sel.sum() < 50:
        return float("nan")
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    mag = np.hypot(gx, gy)[sel]
    v = g[sel]
    steepest = float(np.percentile(mag, 99.5))
    if steepest <= 0:
        return float("inf")
    return float((np.percentile(v, 95) - np.percentile(v, 5)) / steepest)
