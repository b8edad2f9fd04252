"""Props that are not blocks, for the detector's synthetic data: things lying on the table.

Each class implements :class:`picker.sim.world.Prop`: ``draw_ideal`` paints into the
renderer's ideal pinhole canvas (before the blocks, after the table), so the distortion,
lighting and noise of the frame apply to props as to everything else. Coordinates are in
the world frame (m); colours BGR 0-255.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from picker.geometry import transform_points

if TYPE_CHECKING:
    from picker.sim.render import Renderer

_SHIFT = 4
_NEAR = 0.01  # m


def _project(renderer: Renderer, T_camera_world: np.ndarray, P_w: np.ndarray) -> np.ndarray | None:
    """World points (N x 3) to ideal-canvas pixels (N x 2), or None if any is behind."""
    P_c = transform_points(T_camera_world, P_w)
    if np.any(P_c[:, 2] < _NEAR):
        return None
    p = P_c @ renderer.K_ideal.T
    return p[:, :2] / p[:, 2:3]


def _fill(canvas: np.ndarray, px: np.ndarray, color: tuple[float, float, float]) -> None:
    pts = np.round(px * (1 << _SHIFT)).astype(np.int32)
    cv2.fillPoly(canvas, [pts], color, cv2.LINE_AA, _SHIFT)


@dataclass
class FlatShape:
    """A flat polygon on the table (paper, tape, a coin): ``outline`` is N x 2 world x y.

    Usage (an illustration, not run)::

            world.props.append(FlatShape(disc((0.2, 0.05), 0.01), (30, 30, 200)))
    """

    outline: np.ndarray
    color: tuple[float, float, float]
    z: float = 0.0005  # m above the table, so it is drawn on top of it

    def draw_ideal(
        self, renderer: Renderer, canvas: np.ndarray, T_camera_world: np.ndarray
    ) -> None:
        P = np.column_stack([self.outline, np.full(len(self.outline), self.z)])
        px = _project(renderer, T_camera_world, P)
        if px is not None:
            _fill(canvas, px, self.color)


@dataclass
class BlankCube:
    """A plain painted or wooden cube with no animal on it (not a block to detect).

    ``center`` is the world x y of its footprint, ``side`` in m, ``yaw`` in rad.
    """

    center: tuple[float, float]
    side: float
    yaw: float
    color: tuple[float, float, float]

    def draw_ideal(
        self, renderer: Renderer, canvas: np.ndarray, T_camera_world: np.ndarray
    ) -> None:
        h = self.side / 2
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        sq = np.array([[h, h], [-h, h], [-h, -h], [h, -h]]) @ np.array([[c, s], [-s, c]])
        sq += self.center
        top = np.column_stack([sq, np.full(4, self.side)])
        bottom = np.column_stack([sq, np.zeros(4)])
        pt = _project(renderer, T_camera_world, top)
        pb = _project(renderer, T_camera_world, bottom)
        if pt is None or pb is None:
            return
        cam = np.linalg.inv(T_camera_world)[:3, 3]
        col = np.array(self.color, float)
        for i in range(4):
            j = (i + 1) % 4
            mid = (sq[i] + sq[j]) / 2
            n = mid - np.asarray(self.center)
            if n @ (cam[:2] - mid) <= 0:
                continue  # faces away from the camera
            shade = 0.5 + 0.3 * abs(math.cos(math.atan2(n[1], n[0]) - 0.6))
            _fill(canvas, np.array([pt[i], pt[j], pb[j], pb[i]]), tuple(col * shade))
        if cam[2] > self.side:
            _fill(canvas, pt, tuple(col * 0.95))


@dataclass
class Surface:
    """A textured plane at z = 0 that covers the table and the floor around it.

    ``texture`` (H x W x 3 uint8) spans ``extent`` = (x_max, y_max) metres about the origin:
    row 0 is world x = +x_max, column 0 is y = +y_max (seen from above, arm at the bottom),
    like :func:`picker.sim.textures.table_texture`.
    """

    texture: np.ndarray
    extent: tuple[float, float]

    def draw_ideal(
        self, renderer: Renderer, canvas: np.ndarray, T_camera_world: np.ndarray
    ) -> None:
        h, w = self.texture.shape[:2]
        kx, ky = 2 * self.extent[0] / h, 2 * self.extent[1] / w
        # texel (col, row, 1) -> world (x, y, 1); texel centres at integers
        A = np.array(
            [
                [0.0, -kx, self.extent[0] - 0.5 * kx],
                [-ky, 0.0, self.extent[1] - 0.5 * ky],
                [0.0, 0.0, 1.0],
            ]
        )
        H = renderer.K_ideal @ T_camera_world[:3, [0, 1, 3]] @ A
        cv2.warpPerspective(
            self.texture,
            H,
            renderer.canvas_size,
            dst=canvas,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )


def disc(center: tuple[float, float], radius: float, n: int = 24) -> np.ndarray:
    """Outline (n x 2, m) of a disc on the table."""
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.column_stack([np.cos(a), np.sin(a)]) * radius + center


def rectangle(center: tuple[float, float], size: tuple[float, float], yaw: float) -> np.ndarray:
    """Outline (4 x 2, m) of a rectangle on the table, ``size`` (length, width)."""
    lx, ly = size[0] / 2, size[1] / 2
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    return np.array([[lx, ly], [-lx, ly], [-lx, -ly], [lx, -ly]]) @ R.T + center


def random_props(
    rng: np.random.Generator,
    count: int,
    region_x: tuple[float, float],
    region_y: tuple[float, float],
    red_p: float,
    block_side: float,
) -> list[FlatShape | BlankCube]:
    """``count`` random distractors in a region: paper, tape strips, pens, coins, red
    squares and discs (fiducial look-alikes) and blank cubes.

    Args:
        rng: the draw.
        count: how many.
        region_x, region_y: where their centres fall, m.
        red_p: chance that a prop is red.
        block_side: m, sizes the fiducial look-alikes and blank cubes.
    """
    out: list[FlatShape | BlankCube] = []
    for _ in range(count):
        center = (float(rng.uniform(*region_x)), float(rng.uniform(*region_y)))
        yaw = float(rng.uniform(-math.pi, math.pi))
        if rng.random() < red_p:
            color = (
                float(rng.uniform(0, 60)),
                float(rng.uniform(0, 50)),
                float(rng.uniform(150, 240)),
            )
        else:
            rgb = rng.uniform(20, 240, 3)
            color = (float(rgb[0]), float(rgb[1]), float(rgb[2]))
        kind = int(rng.integers(6))
        if kind == 0:  # coin or sticker
            out.append(FlatShape(disc(center, float(rng.uniform(0.003, 0.015))), color))
        elif kind == 1:  # tape square like a fiducial, or a scrap of paper
            side = float(rng.uniform(0.004, 0.03))
            out.append(FlatShape(rectangle(center, (side, side), yaw), color))
        elif kind == 2:  # pen or tape strip
            size = (float(rng.uniform(0.05, 0.14)), float(rng.uniform(0.004, 0.012)))
            out.append(FlatShape(rectangle(center, size, yaw), color))
        elif kind == 3:  # sheet of paper or card
            size = (float(rng.uniform(0.03, 0.1)), float(rng.uniform(0.03, 0.1)))
            out.append(FlatShape(rectangle(center, size, yaw), color))
        elif kind == 4:  # blank cube, wooden or painted
            wood = (120.0, 170.0, 205.0)
            c = wood if rng.random() < 0.5 else color
            side = block_side * float(rng.uniform(0.7, 1.2))
            out.append(BlankCube(center, side, yaw, c))
        else:  # irregular blob (a wrapper, a leaf)
            n = int(rng.integers(5, 9))
            a = np.sort(rng.uniform(0, 2 * math.pi, n))
            r = rng.uniform(0.006, 0.025, n)
            outline = np.column_stack([np.cos(a) * r, np.sin(a) * r]) + center
            out.append(FlatShape(outline, color))
    return out
