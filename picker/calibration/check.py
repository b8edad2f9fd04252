"""Checking a calibration on images: detected vs reprojected corners, undistorted copies, and
one summary figure (per-view RMS bars, residual vectors over the image area).

For each image the board is found, its pose fitted by ``solvePnP`` through the calibration,
and the corners reprojected; the residual of a corner is ``detected - reprojected`` [px].
A good calibration leaves small residuals with no pattern across the image (a swirl or a
radial trend means the distortion is wrong).

Files written to ``out``: ``<image>_corners.png`` (green circles: detected, red crosses:
reprojected, yellow: residual x 20), ``<image>_undistorted.png`` and ``summary.png``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from picker.calibration.boards import Board, detect
from picker.calibration.hand_eye import board_pose
from picker.calibration.images import ImageError, list_images, read_image
from picker.camera import CameraModel
from picker.fileio import atomic_write_bytes
from picker.geometry import transform_points

__all__ = ["CheckReport", "CheckView", "bar_labels", "check_calibration", "summary_figure"]

_GREEN, _RED, _YELLOW = (60, 200, 60), (40, 40, 230), (0, 220, 255)
_ARROW_GAIN = 20.0


@dataclass
class CheckView:
    """One image's check: detected and reprojected corners (N x 2 px), RMS, or why not."""

    name: str
    detected_px: np.ndarray | None = None
    reprojected_px: np.ndarray | None = None
    rms_px: float = math.nan
    reason: str = ""


@dataclass
class CheckReport:
    views: list[CheckView] = field(default_factory=list)
    summary_path: Path | None = None
    size: tuple[int, int] = (0, 0)

    @property
    def rms_px(self) -> float:
        """RMS over every checked corner [px]."""
        r = [v.detected_px - v.reprojected_px for v in self.views if v.detected_px is not None]
        if not r:
            return math.nan
        d = np.concatenate(r)
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))

    def summary(self) -> str:
        lines = [f"{'image':<20} RMS px   note"]
        for v in self.views:
            rms = f"{v.rms_px:7.3f}" if math.isfinite(v.rms_px) else "      -"
            lines.append(f"{v.name:<20} {rms}  {v.reason}")
        n = sum(v.detected_px is not None for v in self.views)
        lines.append(f"overall RMS {self.rms_px:.4f} px over {n} of {len(self.views)} images")
        return "\n".join(lines)


def _write_png(path: Path, image: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ImageError(f"{path}: cannot encode PNG")
    atomic_write_bytes(path, buf.tobytes())


def _draw_corners(image: np.ndarray, v: CheckView) -> np.ndarray:
    out = image.copy()
    assert v.detected_px is not None and v.reprojected_px is not None
    for d, r in zip(v.detected_px, v.reprojected_px, strict=True):
        tip = r + _ARROW_GAIN * (d - r)
        cv2.line(out, _pt(r), _pt(tip), _YELLOW, 1, cv2.LINE_AA, 4)
        cv2.circle(out, _pt(d), 4 * 16, _GREEN, 1, cv2.LINE_AA, 4)
        x, y = r
        for a, b in (((x - 4, y), (x + 4, y)), ((x, y - 4), (x, y + 4))):
            cv2.line(out, _pt(a), _pt(b), _RED, 1, cv2.LINE_AA, 4)
    label = f"{v.name}: RMS {v.rms_px:.3f} px (green detected, red reprojected, yellow x20)"
    (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.42, 1)
    cv2.rectangle(out, (4, 4), (12 + tw, 12 + th), (0, 0, 0), -1)
    cv2.putText(
        out, label, (8, 8 + th), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA
    )
    return out


def _pt(p: np.ndarray | tuple[float, float]) -> tuple[int, int]:
    return int(round(p[0] * 16)), int(round(p[1] * 16))


def check_calibration(
    camera: CameraModel,
    images: str | Path,
    board: Board,
    out: str | Path,
    *,
    log: Callable[[str], None] | None = None,
) -> CheckReport:
    """Check a calibration on a folder of board images and write the figures.

    Raises:
        ImageError: no images, an image whose size differs from the calibration's, or no
            image in which the board is found (the images named; no summary is written).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = list_images(images)
    report = CheckReport(size=camera.size)
    for i, p in enumerate(paths):
        image, why = read_image(p)
        v = CheckView(p.name)
        if image is None:
            v.reason = why
        elif (image.shape[1], image.shape[0]) != camera.size:
            raise ImageError(
                f"{p}: image is {image.shape[1]}x{image.shape[0]} but the calibration is for "
                f"{camera.width}x{camera.height}"
            )
        else:
            det = detect(board, image)
            if det is None:
                v.reason = f"pattern not found ({board.describe()})"
            else:
                T, _ = board_pose(det, camera)
                v.detected_px = det.corners_px
                v.reprojected_px = camera.project(transform_points(T, det.object_points))
                d = v.detected_px - v.reprojected_px
                v.rms_px = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
                _write_png(out / f"{p.stem}_corners.png", _draw_corners(image, v))
            undist = cv2.undistort(image, camera.K, camera.dist)
            _write_png(out / f"{p.stem}_undistorted.png", undist)
        report.views.append(v)
        if log is not None:
            log(f"[{i + 1}/{len(paths)}] {p.name}: " + (v.reason or f"RMS {v.rms_px:.3f} px"))
    if not any(v.detected_px is not None for v in report.views):
        listed = ", ".join(f"{v.name} ({v.reason})" for v in report.views[:5])
        more = f" and {len(report.views) - 5} more" if len(report.views) > 5 else ""
        raise ImageError(
            f"{images}: the board ({board.describe()}) was found in none of the "
            f"{len(report.views)} images, nothing to check: {listed}{more}; check --pattern, "
            "--size (chessboard: inner corners) and the folder"
        )
    report.summary_path = out / "summary.png"
    _write_png(report.summary_path, summary_figure(report))
    return report


def _colour(i: int, n: int) -> tuple[int, int, int]:
    hsv = np.array([[[int(170 * i / max(n - 1, 1)), 200, 230]]], np.uint8)
    b, g, r = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def bar_labels(report: CheckReport) -> list[str]:
    """The label under each RMS bar (one per image with a board), numbered like the files:
    the last number in the file's name (``img7.png``: 7, ``view003.png``: 3), else the
    image's place in the folder counting from 1, so a skipped image does not shift them."""
    labels = []
    for k, v in enumerate(report.views, start=1):
        if v.detected_px is None:
            continue
        numbers = re.findall(r"\d+", Path(v.name).stem)
        labels.append(str(int(numbers[-1])) if numbers else str(k))
    return labels


def summary_figure(report: CheckReport) -> np.ndarray:
    """Left: per-view RMS bars; right: every corner's residual vector (magnified) at its place
    in the image, one colour per view. BGR uint8, 1240 x 560."""
    H, W = 560, 1240
    fig = np.full((H, W, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    views = [v for v in report.views if v.detected_px is not None]
    n = max(len(views), 1)
    # -- bars
    x0, y0, bw, bh = 60, 40, 500, 440
    top = max([v.rms_px for v in views] + [1e-3]) * 1.15
    cv2.putText(fig, "per-view RMS reprojection error [px]", (x0, 25), font, 0.55, (0, 0, 0), 1)
    cv2.rectangle(fig, (x0, y0), (x0 + bw, y0 + bh), (0, 0, 0), 1)
    for k in range(5):
        val = top * k / 4
        y = int(y0 + bh - bh * k / 4)
        cv2.line(fig, (x0 - 4, y), (x0, y), (0, 0, 0), 1)
        cv2.putText(fig, f"{val:.3f}", (5, y + 4), font, 0.35, (0, 0, 0), 1)
    slot = bw / n
    labels = bar_labels(report)
    for i, v in enumerate(views):
        h = int(bh * v.rms_px / top)
        xa = int(x0 + i * slot + 0.15 * slot)
        xb = int(x0 + (i + 1) * slot - 0.15 * slot)
        cv2.rectangle(fig, (xa, y0 + bh - h), (xb, y0 + bh), _colour(i, n), -1)
        if n <= 30:
            cv2.putText(fig, labels[i], (xa, y0 + bh + 14), font, 0.33, (0, 0, 0), 1)
    overall = report.rms_px
    if math.isfinite(overall):
        y = int(y0 + bh - bh * overall / top)
        cv2.line(fig, (x0, y), (x0 + bw, y), (0, 0, 200), 1)
        cv2.putText(fig, f"all {overall:.3f} px", (x0 + bw - 110, y - 5), font, 0.4, (0, 0, 200), 1)
    cv2.putText(fig, "image", (x0 + bw // 2 - 15, y0 + bh + 32), font, 0.45, (0, 0, 0), 1)
    # -- residual vectors over the image area
    w, h = report.size
    s = min(600 / max(w, 1), 440 / max(h, 1))
    ox, oy = 610, 40
    cv2.rectangle(fig, (ox, oy), (ox + int(w * s), oy + int(h * s)), (0, 0, 0), 1)
    pairs = [(v.detected_px, v.reprojected_px) for v in views]
    res = [d - r for d, r in pairs if d is not None and r is not None]
    peak = max([float(np.linalg.norm(r, axis=1).max()) for r in res] + [1e-6])
    gain = 25.0 / peak  # the longest residual draws 25 px long
    for i, ((_, rep), r) in enumerate(zip(pairs, res, strict=True)):
        for p, d in zip(rep, r, strict=True):  # type: ignore[arg-type]
            a = (ox + p[0] * s, oy + p[1] * s)
            b = (a[0] + gain * d[0], a[1] + gain * d[1])
            cv2.arrowedLine(fig, _pt(a), _pt(b), _colour(i, n), 1, cv2.LINE_AA, 4, 0.25)
    cv2.putText(
        fig,
        f"residuals over the {w}x{h} image (longest {peak:.3f} px drawn 25 px)",
        (ox, 25),
        font,
        0.5,
        (0, 0, 0),
        1,
    )
    return fig
