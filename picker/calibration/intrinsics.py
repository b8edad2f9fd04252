"""Camera intrinsics from views of a board: detection, screening, calibration, outliers.

Pipeline (:func:`calibrate_intrinsics`):

1. every image: the board is found (:func:`picker.calibration.boards.detect`, sub-pixel)
   or the image is rejected ("pattern not found"); a found board whose edges are wider than
   ``max_edge_width_px`` is rejected as blurred;
2. ``cv2.calibrateCameraExtended`` on the rest (5 coefficients, or 8 with the rational
   model; optionally fx/fy fixed at 1), which also gives the parameters' standard
   deviations and each view's RMS reprojection error;
3. views whose RMS is an outlier (above ``max(median + 3 * 1.4826 MAD, 2 median,
   outlier_floor_px)``) are rejected and the calibration redone without them, until none is.

Fewer than ``min_views`` usable views raise :class:`TooFewViewsError`, which carries the
per-image records so the caller can still show why.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from picker.calibration.boards import Board, BoardDetection, detect, edge_width_px
from picker.calibration.images import (
    IMAGE_SUFFIXES,
    ImageError,
    common_size,
    image_size,
    list_images,
    natural_key,
    read_image,
    read_images,
    size_mismatch,
)
from picker.camera import CameraModel
from picker.errors import PickerError

__all__ = [
    "IMAGE_SUFFIXES",
    "ImageError",
    "IntrinsicsResult",
    "TooFewViewsError",
    "ViewRecord",
    "calibrate_intrinsics",
    "coverage",
    "detect_views",
    "list_images",
    "natural_key",
    "read_image",
    "read_images",
]

#: Names of the parameters in ``cv2.calibrateCameraExtended``'s stdDeviationsIntrinsics.
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


class TooFewViewsError(PickerError):
    """Fewer usable views than a calibration needs; ``views`` says what became of each."""

    def __init__(self, message: str, views: list[ViewRecord]) -> None:
        super().__init__(message)
        self.views = views


@dataclass
class ViewRecord:
    """What became of one image.

    Attributes:
        name: the image's file name (or a label for live/simulated frames).
        used: whether the final calibration used it.
        reason: why it was rejected ("" when used).
        detection: the board found in it (None when not found or unreadable).
        edge_width_px: blur measure (see :func:`edge_width_px`), nan when not measured.
        rms_px: its RMS reprojection error in the calibration it last took part in.
        rvec, tvec: the board's pose in the camera (Rodrigues, m) from the calibration.
    """

    name: str
    used: bool = False
    reason: str = ""
    detection: BoardDetection | None = None
    edge_width_px: float = math.nan
    rms_px: float = math.nan
    rvec: np.ndarray | None = None
    tvec: np.ndarray | None = None


@dataclass
class IntrinsicsResult:
    """A calibration and the record of how it was made.

    Attributes:
        camera: the calibrated model (5 or 8 distortion coefficients).
        rms_px: overall RMS reprojection error over the used views' corners [px].
        std: one standard deviation of each parameter (``fx``, ``fy``, ``cx``, ``cy`` [px],
            ``k1`` ...), from ``cv2.calibrateCameraExtended``.
        views: every image, used or rejected, in input order.
        board: the board that was used.
        flags: the OpenCV calibration flags.
    """

    camera: CameraModel
    rms_px: float
    std: dict[str, float]
    views: list[ViewRecord]
    board: Board
    flags: int = 0
    coverage: dict = field(default_factory=dict)

    @property
    def used(self) -> list[ViewRecord]:
        return [v for v in self.views if v.used]

    @property
    def rejected(self) -> list[ViewRecord]:
        return [v for v in self.views if not v.used]

    def to_json(self) -> dict:
        """The ``--json`` object: rms_px, fx, fy, cx, cy, dist, used, rejected, std, ..."""
        c = self.camera
        return {
            "rms_px": self.rms_px,
            "fx": c.fx,
            "fy": c.fy,
            "cx": c.cx,
            "cy": c.cy,
            "dist": [float(v) for v in c.dist],
            "image_width": c.width,
            "image_height": c.height,
            "std": self.std,
            "used": [v.name for v in self.used],
            "rejected": [{"image": v.name, "reason": v.reason} for v in self.rejected],
            "per_view_rms_px": {v.name: v.rms_px for v in self.used},
            "coverage": self.coverage,
            "board": self.board.describe(),
        }


def detect_views(
    images: Iterable[tuple[str, np.ndarray | str | None]],
    board: Board,
    *,
    max_edge_width_px: float = 4.0,
    expect_size: tuple[int, int] | None = None,
    progress: Callable[[int, ViewRecord], None] | None = None,
) -> tuple[list[ViewRecord], tuple[int, int] | None]:
    """Find the board in each image and screen out the unusable ones.

    Args:
        images: ``(name, image)`` pairs; an image of None, or a string (why, from
            :func:`read_images`), counts as unreadable.
        board: the board.
        max_edge_width_px: views blurrier than this are rejected.
        expect_size: ``(width, height)`` every image must have. Default: the size most
            of the images with a board have (most images when none has one), so that one
            odd image, first or not, is the one rejected.
        progress: called after each image with its index and record.

    Returns:
        The records and the image size.
    """
    records: list[ViewRecord] = []
    sizes: list[tuple[int, int] | None] = []
    for i, (name, image) in enumerate(images):
        rec = ViewRecord(name)
        if image is None or isinstance(image, str):
            rec.reason = image or "unreadable (not an image OpenCV can decode)"
        elif expect_size is not None and image_size(image) != tuple(expect_size):
            rec.reason = size_mismatch(image_size(image), expect_size)
        else:
            _screen(rec, image, board, max_edge_width_px)
        sizes.append(None if image is None or isinstance(image, str) else image_size(image))
        records.append(rec)
        if progress is not None:
            progress(i, rec)
    found = [sz for r, sz in zip(records, sizes, strict=True) if r.detection is not None and sz]
    size = expect_size or common_size(sizes, found)
    if expect_size is None and size is not None:
        for rec, sz in zip(records, sizes, strict=True):
            if sz is not None and sz != size:
                rec.reason, rec.detection = size_mismatch(sz, size), None
    return records, size


def _screen(rec: ViewRecord, image: np.ndarray, board: Board, max_edge_width_px: float) -> None:
    """Detect the board in one image; a miss or a blurred board sets ``rec.reason``."""
    det = detect(board, image)
    if det is None:
        rec.reason = f"pattern not found ({board.describe()})"
        return
    rec.detection = det
    rec.edge_width_px = edge_width_px(image, det)
    if rec.edge_width_px > max_edge_width_px:
        rec.reason = f"blurred (edge width {rec.edge_width_px:.1f} px > {max_edge_width_px:.1f})"


def _flags(model: int, fix_aspect: bool) -> int:
    if model not in (5, 8):
        raise PickerError(f"distortion model must be 5 or 8 coefficients, got {model}")
    flags = cv2.CALIB_RATIONAL_MODEL if model == 8 else 0
    if fix_aspect:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    return flags


def _run(
    views: Sequence[ViewRecord], size: tuple[int, int], flags: int, model: int
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, list, list, np.ndarray]:
    obj = [v.detection.object_points.astype(np.float32) for v in views]  # type: ignore[union-attr]
    img = [v.detection.corners_px.astype(np.float32).reshape(-1, 1, 2) for v in views]  # type: ignore[union-attr]
    K0 = np.eye(3)
    rms, K, dist, rvecs, tvecs, std_in, _std_ex, per_view = cv2.calibrateCameraExtended(
        obj,
        img,
        size,
        K0,
        np.zeros(model),
        flags=flags,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
    )
    return (
        float(rms),
        np.asarray(K),
        np.asarray(dist).ravel()[:model],
        np.asarray(std_in).ravel(),
        list(rvecs),
        list(tvecs),
        np.asarray(per_view).ravel(),
    )


def outlier_threshold(rms: np.ndarray, floor_px: float) -> float:
    """Per-view RMS above which a view is an outlier [px]:
    ``max(median + 3 * 1.4826 * MAD, 2 * median, floor_px)``."""
    med = float(np.median(rms))
    mad = float(np.median(np.abs(rms - med)))
    return max(med + 3 * 1.4826 * mad, 2 * med, floor_px)


def calibrate_intrinsics(
    records: list[ViewRecord],
    size: tuple[int, int],
    board: Board,
    *,
    model: int = 5,
    fix_aspect: bool = False,
    min_views: int = 8,
    outlier_floor_px: float = 0.3,
) -> IntrinsicsResult:
    """Calibrate from screened views (:func:`detect_views`), rejecting outliers.

    Args:
        records: the views; those with a detection and no reason are candidates. Updated in
            place (used, reason, rms_px, pose).
        size: image ``(width, height)``.
        board: the board.
        model: 5 (k1, k2, p1, p2, k3) or 8 (rational: ... k4, k5, k6) coefficients.
        fix_aspect: estimate one focal length (fx = fy).
        min_views: refuse with fewer usable views than this.
        outlier_floor_px: never reject a view whose RMS is below this.

    Raises:
        TooFewViewsError: fewer than ``min_views`` usable views (before or after rejection).
    """
    flags = _flags(model, fix_aspect)
    cand = [r for r in records if r.detection is not None and not r.reason]
    _check_count(records, cand, min_views, board)
    while True:
        rms, K, dist, std, rvecs, tvecs, per_view = _run(cand, size, flags, model)
        for r, e, rv, tv in zip(cand, per_view, rvecs, tvecs, strict=True):
            r.rms_px, r.rvec, r.tvec = float(e), rv.ravel(), tv.ravel()
        limit = outlier_threshold(per_view, outlier_floor_px)
        bad = [r for r in cand if r.rms_px > limit]
        if not bad:
            break
        for r in bad:
            r.reason = f"outlier (RMS {r.rms_px:.3f} px > {limit:.3f} px)"
        cand = [r for r in cand if not r.reason]
        _check_count(records, cand, min_views, board)
    for r in cand:
        r.used = True
    names = _STD_NAMES[: 4 + model]
    std_d = {n: float(s) for n, s in zip(names, std[: len(names)], strict=True)}
    if fix_aspect:
        std_d["fx"] = std_d["fy"] * K[0, 0] / K[1, 1]
    try:
        camera = CameraModel(K, dist, size[0], size[1])
    except ValueError as e:  # degenerate views: calibrateCamera's answer is no camera
        raise PickerError(
            f"the views give no sound camera ({e}): too few or too alike views, or the "
            "wrong --size/--square; nothing written"
        ) from None
    return IntrinsicsResult(
        camera=camera,
        rms_px=rms,
        std=std_d,
        views=records,
        board=board,
        flags=flags,
        coverage=coverage([r.detection.corners_px for r in cand], size),  # type: ignore[union-attr]
    )


def _check_count(
    records: list[ViewRecord], cand: list[ViewRecord], min_views: int, board: Board
) -> None:
    if len(cand) >= min_views:
        return
    for r in cand:
        r.reason = "usable, but too few usable views to calibrate"
    found = sum(r.detection is not None for r in records)
    odd = [r for r in records if r.reason.startswith("image size ")]
    hint = ""
    if odd:
        hint = (
            f"; {len(odd)} of another size: "
            + ", ".join(f"{r.name} ({r.reason.split()[2]})" for r in odd[:5])
            + (" ..." if len(odd) > 5 else "")
        )
    elif found == 0 and records:
        hint = (
            f"; the pattern was found in none of the {len(records)} images: check --pattern "
            "and --size (chessboard: inner corners, e.g. 9x6; ChArUco: squares, e.g. 7x5)"
        )
    raise TooFewViewsError(
        f"only {len(cand)} usable views of {len(records)} images; a calibration needs at "
        f"least {min_views}{hint}: nothing written",
        records,
    )


def coverage(corner_sets: Sequence[np.ndarray], size: tuple[int, int], grid: int = 3) -> dict:
    """How much of the image the corners covered.

    Returns:
        ``{"area": fraction of the image inside some view's corner hull,
        "regions": grid x grid list of the fraction of all corners in each region (rows top
        to bottom), "regions_hit": regions that hold at least 1 % of the corners}``.
    """
    w, h = size
    scale = 8  # the hull mask at 1/8 resolution
    mask = np.zeros((h // scale + 1, w // scale + 1), np.uint8)
    counts = np.zeros((grid, grid))
    for c in corner_sets:
        hull = cv2.convexHull((c / scale).astype(np.float32)).astype(np.int32)
        cv2.fillConvexPoly(mask, hull, 1)
        ix = np.clip((c[:, 0] / w * grid).astype(int), 0, grid - 1)
        iy = np.clip((c[:, 1] / h * grid).astype(int), 0, grid - 1)
        np.add.at(counts, (iy, ix), 1)
    total = max(counts.sum(), 1.0)
    frac = counts / total
    return {
        "area": float(mask.mean()),
        "regions": [[round(float(v), 4) for v in row] for row in frac],
        "regions_hit": int((frac >= 0.01).sum()),
    }


def save_result(
    result: IntrinsicsResult, path: str | Path, fmt: str = "opencv", camera_name: str = "camera"
) -> Path | None:
    """Write the calibrated camera atomically, keeping the previous file as ``.bak``.

    ``fmt="opencv"``: ``cv2.FileStorage`` YAML with the keys OpenCV's calibration sample
    writes (``camera_matrix``, ``distortion_coefficients``, ``image_width``, ``image_height``,
    ``avg_reprojection_error``, ``nr_of_frames``, board size, square size). ``fmt="ros"``:
    ROS ``camera_info`` YAML. Returns the backup's path when one was made.
    """
    import time

    from picker.camera import save_opencv_yaml, save_ros_yaml

    b = result.board
    comment = (
        f"picker calibrate camera: {b.describe()}, {len(result.used)} views, "
        f"RMS {result.rms_px:.4f} px"
    )
    if fmt == "ros":
        return save_ros_yaml(result.camera, path, camera_name, comment=comment, backup=True)
    if fmt != "opencv":
        raise PickerError(f"unknown camera file format {fmt!r}: expected opencv or ros")
    extra: dict[str, int | float | str] = {
        "calibration_time": time.strftime("%a %b %d %H:%M:%S %Y", time.gmtime()),
        "nr_of_frames": len(result.used),
        "board_width": b.pattern_size[0],
        "board_height": b.pattern_size[1],
        "square_size": b.square,
        "flags": int(result.flags),
        "avg_reprojection_error": float(result.rms_px),
    }
    return save_opencv_yaml(result.camera, path, comment=comment, extra=extra, backup=True)
