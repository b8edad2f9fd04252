"""Baselines measured beside each benchmark, on the same input in the same run.

Machines here differ 2-4x in speed, so a time alone says little; its ratio to a fixed,
well-known piece of work on the same frames travels between machines.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import cv2
import numpy as np

#: The two red hue bands of the baseline threshold (OpenCV hue 0-180), S and V >= 70.
_RED_BANDS = (((0, 70, 70), (10, 255, 255)), ((170, 70, 70), (180, 255, 255)))


def hsv_components(image_bgr: np.ndarray) -> int:
    """One full-frame HSV threshold (both red bands) + connected components; the count.

    Example:
        >>> img = np.zeros((48, 64, 3), np.uint8); img[10:20, 10:20] = (0, 0, 255)
        >>> hsv_components(img)
        2
    """
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    (lo1, hi1), (lo2, hi2) = _RED_BANDS
    mask = cv2.bitwise_or(cv2.inRange(hsv, lo1, hi1), cv2.inRange(hsv, lo2, hi2))
    n, _, _, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    return int(n)


def hsv_components_ms(frames: Iterable[np.ndarray], repeats: int = 1) -> list[float]:
    """Wall time [ms] of :func:`hsv_components` on each frame (best of ``repeats``)."""
    out = []
    for f in frames:
        best = float("inf")
        for _ in range(repeats):
            t = time.perf_counter()
            hsv_components(f)
            best = min(best, time.perf_counter() - t)
        out.append(best * 1e3)
    return out


def remap_ms(image_bgr: np.ndarray, n: int = 50) -> list[float]:
    """Wall time [ms] of one ``cv2.remap`` of the frame through float maps, ``n`` times.

    The maps are a small fixed warp (a 0.5 % zoom about the centre), so every pixel is
    interpolated, as the renderer's distortion remap does.
    """
    h, w = image_bgr.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx = (u - w / 2) * 0.995 + w / 2
    my = (v - h / 2) * 0.995 + h / 2
    out = []
    for _ in range(n):
        t = time.perf_counter()
        cv2.remap(image_bgr, mx, my, cv2.INTER_LINEAR)
        out.append((time.perf_counter() - t) * 1e3)
    return out
