"""Procedural animal silhouettes for the blocks' top faces: the detector's classes.

Each glyph is drawn into a square texture as filled shapes in a unit box ([-1, 1]^2, y down),
so the same function serves any texture size. The shapes are deliberately distinct in
outline (ears, fins, wings) so that a detector must learn shape, not colour.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

Draw = Callable[[np.ndarray, tuple[int, int, int]], None]
_SHIFT = 4  # fixed-point bits for sub-pixel shape coordinates


def _pts(img: np.ndarray, xy: list[tuple[float, float]]) -> np.ndarray:
    s = img.shape[0] / 2.0
    return (np.array([[(x + 1) * s, (y + 1) * s] for x, y in xy]) * (1 << _SHIFT)).astype(np.int32)


def _poly(img: np.ndarray, color: tuple[int, int, int], xy: list[tuple[float, float]]) -> None:
    cv2.fillPoly(img, [_pts(img, xy)], color, cv2.LINE_AA, _SHIFT)


def _ellipse(img, color, c, axes, angle=0.0) -> None:
    s = img.shape[0] / 2.0
    center = (int((c[0] + 1) * s * (1 << _SHIFT)), int((c[1] + 1) * s * (1 << _SHIFT)))
    ax = (int(axes[0] * s * (1 << _SHIFT)), int(axes[1] * s * (1 << _SHIFT)))
    cv2.ellipse(img, center, ax, angle, 0, 360, color, -1, cv2.LINE_AA, _SHIFT)


def _hole(img: np.ndarray, c, r: float) -> None:
    # The wood shows through (eyes): paint with the texture's own colour at that spot.
    s = img.shape[0] / 2.0
    px = (int((c[0] + 1) * s), int((c[1] + 1) * s))
    bg = tuple(int(v) for v in img[min(px[1], img.shape[0] - 1), min(px[0], img.shape[1] - 1)])
    _ellipse(img, bg, c, (r, r))


def draw_cat(img: np.ndarray, color: tuple[int, int, int]) -> None:
    """Sitting cat seen from the front: round head with two pointed ears on a pear body."""
    _ellipse(img, color, (0.0, 0.25), (0.38, 0.42))  # body
    _ellipse(img, color, (0.0, -0.28), (0.27, 0.24))  # head
    _poly(img, color, [(-0.27, -0.35), (-0.22, -0.62), (-0.06, -0.45)])  # ears
    _poly(img, color, [(0.27, -0.35), (0.22, -0.62), (0.06, -0.45)])
    _poly(img, color, [(0.3, 0.55), (0.62, 0.35), (0.66, 0.42), (0.36, 0.64)])  # tail


def draw_fish(img: np.ndarray, color: tuple[int, int, int]) -> None:
    """Fish in profile: lens-shaped body, forked tail, dorsal fin."""
    _ellipse(img, color, (-0.1, 0.0), (0.48, 0.26))
    _poly(img, color, [(0.3, 0.0), (0.65, -0.3), (0.55, 0.0), (0.65, 0.3)])
    _poly(img, color, [(-0.25, -0.2), (0.0, -0.42), (0.12, -0.2)])
    _hole(img, (-0.35, -0.05), 0.05)


def draw_bird(img: np.ndarray, color: tuple[int, int, int]) -> None:
    """Bird in flight: small body, two swept wings, beak and tail."""
    _ellipse(img, color, (0.0, 0.1), (0.32, 0.14), angle=-10)
    _poly(img, color, [(-0.1, 0.0), (-0.55, -0.55), (-0.05, -0.25), (0.15, 0.0)])  # wing
    _poly(img, color, [(0.0, 0.05), (0.35, -0.6), (0.25, -0.15), (0.2, 0.05)])  # far wing
    _ellipse(img, color, (-0.35, 0.05), (0.13, 0.11))  # head
    _poly(img, color, [(-0.46, 0.0), (-0.64, 0.06), (-0.46, 0.11)])  # beak
    _poly(img, color, [(0.28, 0.1), (0.62, 0.0), (0.6, 0.3)])  # tail


def draw_turtle(img: np.ndarray, color: tuple[int, int, int]) -> None:
    """Turtle from above: domed shell, four legs, head and a short tail."""
    _ellipse(img, color, (0.0, 0.0), (0.36, 0.3))
    for sx in (-1, 1):
        for sy in (-1, 1):
            _ellipse(img, color, (0.3 * sx, 0.3 * sy), (0.1, 0.12), angle=30 * sx * sy)
    _ellipse(img, color, (-0.5, 0.0), (0.13, 0.1))
    _poly(img, color, [(0.34, -0.05), (0.55, 0.0), (0.34, 0.05)])


GLYPHS: dict[str, Draw] = {
    "cat": draw_cat,
    "fish": draw_fish,
    "bird": draw_bird,
    "turtle": draw_turtle,
}
