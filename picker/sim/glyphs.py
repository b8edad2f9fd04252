"""Procedural glyphs for the blocks' top faces, drawn from the shapes in ``sim/glyphs.toml``.

A scene's class without a photo (``[blocks.faces]``) is painted with the glyph of its name.
Each glyph is a list of filled shapes in a unit box ([-1, 1]^2, y down), so the same
description serves any texture size; the names and shapes are data, not code.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from picker.config import Num, Pair, Seq, TableSchema, brief, config_error, load_toml
from picker.paths import data_path

__all__ = ["Shape", "draw_glyph", "glyph_names", "load_glyphs"]

_SHIFT = 4  # fixed-point bits for sub-pixel shape coordinates
_UNIT = Num(ge=-2.0, le=2.0)  # unit-box coordinates, with room for shapes that overhang
_SHAPE = TableSchema(
    {
        "ellipse": Seq(_UNIT, length=4, default=None),
        "angle": Num(ge=-360.0, le=360.0, default=0.0),
        "polygon": Seq(Pair(_UNIT, ordered=False), min_len=3, default=None),
        "hole": Seq(_UNIT, length=3, default=None),
    }
)


@dataclass(frozen=True)
class Shape:
    """One filled shape of a glyph: ``kind`` "ellipse" (x, y, half-width, half-height),
    "polygon" (x0, y0, x1, y1, ...) or "hole" (x, y, r), in unit-box coordinates."""

    kind: str
    values: tuple[float, ...]
    angle: float = 0.0  # deg, ellipses only


def _shape(path: Path, key: str, doc: dict) -> Shape:
    given = [k for k in ("ellipse", "polygon", "hole") if doc[k] is not None]
    if len(given) != 1:
        raise config_error(path, key, f"expected one of ellipse, polygon or hole, got {given}")
    kind = given[0]
    values = doc[kind]
    if kind == "polygon":
        values = tuple(v for xy in values for v in xy)
    return Shape(kind, tuple(values), doc["angle"])


@lru_cache(maxsize=8)
def load_glyphs(path: Path | None = None) -> dict[str, tuple[Shape, ...]]:
    """The glyph library: name -> its shapes, in drawing order (default ``sim/glyphs.toml``).

    Raises:
        ConfigError: naming the file, the glyph and shape, and the problem.
    """
    path = path or data_path("sim", "glyphs.toml")
    doc = load_toml(path, TableSchema({}, open=True), "glyph file")
    glyphs = {}
    for name, shapes in doc.items():
        if not isinstance(shapes, list) or not shapes:
            raise config_error(path, name, f"expected a list of shapes, got {brief(shapes)}")
        keys = [f"{name}[{i}]" for i in range(len(shapes))]
        glyphs[name] = tuple(
            _shape(path, k, _SHAPE.check(s, path, k)) for k, s in zip(keys, shapes, strict=True)
        )
    return glyphs


def glyph_names() -> tuple[str, ...]:
    """The shipped glyphs' names, sorted."""
    return tuple(sorted(load_glyphs()))


def _fixed(img: np.ndarray, x: float, y: float) -> tuple[int, int]:
    s = img.shape[0] / 2.0
    return int((x + 1) * s * (1 << _SHIFT)), int((y + 1) * s * (1 << _SHIFT))


def _ellipse(img, color, c, axes, angle: float = 0.0) -> None:
    s = img.shape[0] / 2.0
    ax = (int(axes[0] * s * (1 << _SHIFT)), int(axes[1] * s * (1 << _SHIFT)))
    cv2.ellipse(img, _fixed(img, *c), ax, angle, 0, 360, color, -1, cv2.LINE_AA, _SHIFT)


def _polygon(img: np.ndarray, color: tuple[int, int, int], xy: np.ndarray) -> None:
    s = img.shape[0] / 2.0
    pts = ((xy + 1) * s * (1 << _SHIFT)).astype(np.int32)
    cv2.fillPoly(img, [pts], color, cv2.LINE_AA, _SHIFT)


def _hole(img: np.ndarray, c: tuple[float, float], r: float) -> None:
    # The wood shows through (eyes): paint with the texture's own colour at that spot.
    s = img.shape[0] / 2.0
    px = (int((c[0] + 1) * s), int((c[1] + 1) * s))
    bg = tuple(int(v) for v in img[min(px[1], img.shape[0] - 1), min(px[0], img.shape[1] - 1)])
    _ellipse(img, bg, c, (r, r))


def draw_glyph(name: str, img: np.ndarray, color: tuple[int, int, int]) -> None:
    """Draw the glyph ``name`` of the shipped library into the square image ``img``."""
    for sh in load_glyphs()[name]:
        v = sh.values
        if sh.kind == "ellipse":
            _ellipse(img, color, (v[0], v[1]), (v[2], v[3]), sh.angle)
        elif sh.kind == "polygon":
            _polygon(img, color, np.array(v).reshape(-1, 2))
        else:
            _hole(img, (v[0], v[1]), v[2])
