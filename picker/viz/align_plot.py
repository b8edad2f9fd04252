"""PNG figures of an alignment run (seed 003 figures 32-35): feature trajectories in the
image plane, and the feature error over time. Drawn with OpenCV, no plotting library."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from picker.visual_servo.align import AlignResult

_COLORS = ((40, 40, 220), (40, 160, 40), (200, 120, 30), (30, 170, 230))  # BGR per corner


def _panel(w: int, h: int) -> np.ndarray:
    return np.full((h, w, 3), 255, np.uint8)


def trajectories_image(result: AlignResult, size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """Each corner's path in the image (line), its start (square) and s* (circle)."""
    img = _panel(*size)
    cv2.rectangle(img, (0, 0), (size[0] - 1, size[1] - 1), (0, 0, 0), 1)
    feats = np.array([s.features_px for s in result.steps if np.isfinite(s.features_px).all()])
    for k in range(4):
        if len(feats):
            pts = np.round(feats[:, k] * 16).astype(np.int32)
            cv2.polylines(img, [pts], False, _COLORS[k], 1, cv2.LINE_AA, 4)
            x, y = feats[0, k]
            cv2.rectangle(img, (int(x) - 3, int(y) - 3), (int(x) + 3, int(y) + 3), _COLORS[k], 1)
        x, y = result.s_star_px[k]
        cv2.circle(img, (int(round(x)), int(round(y))), 5, _COLORS[k], 1, cv2.LINE_AA)
    cv2.putText(
        img,
        "feature trajectories (image plane, px); o = s*",
        (8, 18),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    return img


def time_ticks(t_max: float, most: int = 6) -> list[float]:
    """Tick positions [s] for a time axis of ``t_max`` seconds: a 1-2-5 step, at most ``most``.

    Example:
        >>> time_ticks(3.2)
        [0.0, 1.0, 2.0, 3.0]
        >>> time_ticks(31.0)
        [0.0, 10.0, 20.0, 30.0]
    """
    step = next(
        m * 10.0**d
        for d in range(-3, 9)
        for m in (1, 2, 5)
        if int(t_max / (m * 10.0**d) + 1e-9) < most
    )
    return [k * step for k in range(int(t_max / step + 1e-9) + 1)]


def error_image(
    result: AlignResult, size: tuple[int, int] = (640, 480), tol_px: float = 0.5
) -> np.ndarray:
    """RMS feature error [px] against time [s], log scale, with the tolerance line."""
    w, h = size
    img = _panel(w, h)
    left, right, top, bottom = 60, 20, 30, 40
    t = np.array([s.t for s in result.steps]) - result.t_start
    e = np.array([s.error_rms_px for s in result.steps])
    good = np.isfinite(e) & (e > 0)
    if not good.any():
        return img
    lo, hi = math.floor(math.log10(max(e[good].min(), 0.01))), math.ceil(math.log10(e[good].max()))
    hi = max(hi, lo + 1)
    t_max = max(float(t[-1]), 1e-3)

    def xy(tt: float, ee: float) -> tuple[int, int]:
        x = left + (w - left - right) * tt / t_max
        y = top + (h - top - bottom) * (hi - math.log10(max(ee, 10.0**lo))) / (hi - lo)
        return int(round(x)), int(round(y))

    cv2.rectangle(img, (left, top), (w - right, h - bottom), (0, 0, 0), 1)
    for d in range(lo, hi + 1):
        _, y = xy(0, 10.0**d)
        cv2.line(img, (left, y), (w - right, y), (220, 220, 220), 1)
        cv2.putText(
            img,
            f"{10.0**d:g}",
            (8, y + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    for k in time_ticks(t_max):
        x, _ = xy(k, 10.0**lo)
        cv2.putText(
            img, f"{k:g}", (x - 4, h - bottom + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
            cv2.LINE_AA,
        )  # fmt: skip
    cv2.putText(
        img, "time since the alignment began [s]", (left + (w - left - right) // 2 - 110, h - 8),
        cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA,
    )  # fmt: skip
    _, ytol = xy(0, tol_px)
    cv2.line(img, (left, ytol), (w - right, ytol), (40, 40, 220), 1, cv2.LINE_AA)
    # the loop's phases (AlignStep.phase): a grey line and the name where each begins
    for i, s in enumerate(result.steps):
        if s.phase and (i == 0 or s.phase != result.steps[i - 1].phase):
            x, _ = xy(float(t[i]), 10.0**lo)
            cv2.line(img, (x, top), (x, h - bottom), (170, 170, 170), 1)
            cv2.putText(
                img, s.phase, (x + 3, top + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (90, 90, 90), 1,
                cv2.LINE_AA,
            )  # fmt: skip
    pts = np.array([xy(a, b) for a, b in zip(t[good], e[good], strict=True)], np.int32)
    cv2.polylines(img, [pts], False, (120, 60, 0), 1, cv2.LINE_AA)
    cv2.putText(
        img,
        "RMS feature error [px] vs time [s]; red = tolerance",
        (left, 20),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    return img


def save_alignment_png(result: AlignResult, path: str | Path, tol_px: float = 0.5) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.hstack([trajectories_image(result), error_image(result, tol_px=tol_px)])
    ok, buf = cv2.imencode(".png", img)
    from picker.fileio import atomic_write_bytes

    atomic_write_bytes(path, buf.tobytes())
    return path
