"""Textures: wood for the blocks (with the class glyph painted on, or the class's photo in
its place), and the table."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from picker.sim.faces import face_texture
from picker.sim.glyphs import draw_glyph
from picker.sim.scene import BinSpec

TOP_TEXTURE_PX = 160  # top-face texture side; ~0.2 mm per texel for a 30 mm cube


def wood(size: int, seed: int) -> np.ndarray:
    """Pale wood: a base colour, wavy grain and fine speckle. BGR uint8, size x size."""
    rng = np.random.default_rng(seed)
    base = np.array([120.0, 172.0, 208.0]) + rng.uniform(-12, 12, 3)  # BGR
    y, x = np.mgrid[0:size, 0:size] / size
    angle = rng.uniform(0, np.pi)
    u = x * np.cos(angle) + y * np.sin(angle)
    v = -x * np.sin(angle) + y * np.cos(angle)
    grain = np.sin(2 * np.pi * (rng.uniform(7, 12) * u + 0.35 * np.sin(2 * np.pi * 1.7 * v)))
    shade = 1.0 + 0.05 * grain + 0.02 * rng.standard_normal((size, size))
    return np.clip(base[None, None, :] * shade[..., None], 0, 255).astype(np.uint8)


@lru_cache(maxsize=256)
def block_top(
    label: str,
    seed: int,
    paint_bgr: tuple[int, int, int],
    glyph_fraction: float,
    face: str | None = None,
) -> np.ndarray:
    """Top face of a block: wood with the class glyph painted in the central square, or,
    where the scene gives the class a photo (``face``, a file), that photo over the whole face.

    ``glyph_fraction`` is the glyph box's side as a fraction of the face. The fiducials are
    not in the texture: the renderer draws them as exact polygons, for sub-pixel centroids.
    A photo is the block as it is: no random flip (its turns come from the block's yaw).
    """
    if face is not None:
        return face_texture(face, TOP_TEXTURE_PX)
    tex = wood(TOP_TEXTURE_PX, seed)
    g = int(round(TOP_TEXTURE_PX * glyph_fraction))
    o = (TOP_TEXTURE_PX - g) // 2
    roi = np.ascontiguousarray(tex[o : o + g, o : o + g])
    rng = np.random.default_rng(seed + 1)
    # A random flip: a toy's glyphs are not all printed the same way round.
    draw_glyph(label, roi, paint_bgr)
    if rng.random() < 0.5:
        roi = roi[:, ::-1]
    tex[o : o + g, o : o + g] = roi
    tex.setflags(write=False)
    return tex


def table_texture(
    size_m: tuple[float, float],
    color_bgr: tuple[int, int, int],
    bins: tuple[BinSpec, ...],
    px_per_m: float,
    seed: int,
) -> np.ndarray:
    """The table top with the bins painted on, in table coordinates.

    Texel (i, j) covers world x = size_x/2 - (i + 0.5)/px_per_m, y = size_y/2 - (j + 0.5)/px_per_m:
    rows run towards -x and columns towards -y, so the image reads as seen from above with
    the arm at the bottom.
    """
    rng = np.random.default_rng(seed)
    h, w = int(size_m[0] * px_per_m), int(size_m[1] * px_per_m)
    tex = np.empty((h, w, 3), np.float32)
    tex[:] = color_bgr
    speckle = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 1.5)
    tex *= (1.0 + 0.03 * speckle)[..., None]
    for b in bins:
        cx, cy = b.center
        sx, sy = b.size
        # row = (size_x/2 - x) * s, col = (size_y/2 - y) * s
        r0, r1 = (
            (size_m[0] / 2 - (cx + sx / 2)) * px_per_m,
            (size_m[0] / 2 - (cx - sx / 2)) * px_per_m,
        )
        c0, c1 = (
            (size_m[1] / 2 - (cy + sy / 2)) * px_per_m,
            (size_m[1] / 2 - (cy - sy / 2)) * px_per_m,
        )
        rim = 0.004 * px_per_m
        cv2.rectangle(tex, (int(c0), int(r0)), (int(c1), int(r1)), [0.6 * v for v in b.color], -1)
        cv2.rectangle(
            tex, (int(c0 + rim), int(r0 + rim)), (int(c1 - rim), int(r1 - rim)), list(b.color), -1
        )
    return np.clip(tex, 0, 255).astype(np.uint8)
