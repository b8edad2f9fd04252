"""The simulated table: blocks with glyphs and corner fiducials, and bins, in the world frame.

World frame: the table top is z = 0, the arm base at the origin, x forward, y left.
A block's frame sits at the centre of its top face, z up, x and y along its edges; its
four fiducials are at (+-c, +-c, 0) with c = side/2 - inset - fiducial_side/2.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from picker.errors import PickerError
from picker.geometry import make_T, rot_z
from picker.interfaces import Clock
from picker.sim.scene import BinSpec, Scene
from picker.sim.table_motion import TableMotion

#: Corner order of ``Block.fiducials_block``: the block's (+x,+y), (-x,+y), (-x,-y), (+x,-y).
_CORNERS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


@dataclass
class Block:
    """One wooden cube. ``T_world_block`` is the pose of its top-face centre."""

    id: int
    label: str
    side: float
    fiducial_side: float
    fiducial_inset: float
    T_world_block: np.ndarray
    paint_bgr: tuple[int, int, int]
    texture_seed: int
    fiducial_color_bgr: tuple[int, int, int] = (25, 20, 200)
    #: the photo of its top face (a file; the scene's ``[blocks.faces]``), painted in
    #: place of the class glyph; None: the glyph
    face: str | None = None
    held: bool = False
    in_bin: str | None = None

    @property
    def fiducial_offset(self) -> float:
        return self.side / 2 - self.fiducial_inset - self.fiducial_side / 2

    @property
    def fiducials_block(self) -> np.ndarray:
        """Fiducial centres in the block frame, 4 x 3."""
        c = self.fiducial_offset
        return np.column_stack([_CORNERS * c, np.zeros(4)])

    def fiducial_squares_block(self) -> np.ndarray:
        """Each fiducial's four corners in the block frame, 4 x 4 x 3 (fiducial, corner, xyz)."""
        h = self.fiducial_side / 2
        sq = np.column_stack([_CORNERS * h, np.zeros(4)])
        return self.fiducials_block[:, None, :] + sq[None, :, :]

    @property
    def glyph_fraction(self) -> float:
        """Side of the painted class glyph's square over the face side (between the
        fiducials, overlapping them a little; at most 0.8)."""
        f = 1.0 - 2.0 * (self.fiducial_inset + self.fiducial_side) / self.side + 0.2
        return min(f, 0.8)

    def glyph_corners_block(self) -> np.ndarray:
        """Corners of the glyph's square on the top face, block frame, 4 x 3."""
        h = self.side / 2 * self.glyph_fraction
        return np.column_stack([_CORNERS * h, np.zeros(4)])

    def corners_block(self) -> np.ndarray:
        """The cube's 8 corners in the block frame: top face (z = 0) then bottom, 8 x 3."""
        h = self.side / 2
        top = np.column_stack([_CORNERS * h, np.zeros(4)])
        bottom = top - [0.0, 0.0, self.side]
        return np.vstack([top, bottom])

    @property
    def yaw(self) -> float:
        R = self.T_world_block[:3, :3]
        return math.atan2(R[1, 0], R[0, 0])


if TYPE_CHECKING:
    from picker.sim.render import Renderer


class Prop(Protocol):
    """Something lying on the table that is not a block: a calibration board, a distractor.

    The renderer draws props after the table and before the blocks (painter's order: a
    prop is flat on the table or lower than any block), into its ideal pinhole canvas.
    """

    def draw_ideal(
        self, renderer: Renderer, canvas: np.ndarray, T_camera_world: np.ndarray
    ) -> None: ...


@dataclass
class World:
    scene: Scene
    blocks: list[Block]
    bins: tuple[BinSpec, ...]
    T_world_base: np.ndarray = field(default_factory=lambda: np.eye(4))
    props: list[Prop] = field(default_factory=list)

    def block(self, block_id: int) -> Block:
        for b in self.blocks:
            if b.id == block_id:
                return b
        raise KeyError(f"no block with id {block_id}")

    def bin_at(self, xy: np.ndarray) -> BinSpec | None:
        """The bin whose footprint contains the world point (x, y), if any."""
        for b in self.bins:
            if (
                abs(xy[0] - b.center[0]) <= b.size[0] / 2
                and abs(xy[1] - b.center[1]) <= b.size[1] / 2
            ):
                return b
        return None


class PlacementError(PickerError):
    """The scene's region cannot hold that many blocks with the required gap."""


_PAINTS = ((40, 40, 40), (120, 60, 20), (30, 90, 30), (110, 40, 90), (20, 60, 130))


def block_pose(x: float, y: float, yaw: float, side: float) -> np.ndarray:
    """``T_world_block`` of a cube resting on the table (top face at z = side)."""
    return make_T(rot_z(yaw), [x, y, side])


def _in_region(scene: Scene, x: float, y: float) -> bool:
    """Inside the scene's polar limits (distance and bearing from the base), if it has any."""
    if (
        scene.region_r is not None
        and not scene.region_r[0] <= math.hypot(x, y) <= scene.region_r[1]
    ):
        return False
    b = scene.region_bearing
    return b is None or b[0] <= math.atan2(y, x) <= b[1]


def _square(x: float, y: float, yaw: float, h: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[x, y]]) + np.array([[h, h], [-h, h], [-h, -h], [h, -h]]) @ [[c, s], [-s, c]]


def block_outline(block: Block) -> np.ndarray:
    """The block's footprint on the table (x, y), 4 x 2 [m]."""
    T = block.T_world_block
    return _square(float(T[0, 3]), float(T[1, 3]), block.yaw, block.side / 2)


def squares_apart(a: np.ndarray, b: np.ndarray, gap: float) -> bool:
    """Whether two convex outlines (N x 2) are at least ``gap`` apart along some axis of
    their edges (separating axis test; ``gap`` 0: they may touch, never overlap)."""
    for poly in (a, b):
        for i in range(len(poly)):
            e = poly[(i + 1) % len(poly)] - poly[i]
            n = np.array([-e[1], e[0]]) / max(float(np.hypot(*e)), 1e-12)
            pa, pb = a @ n, b @ n
            if pa.min() >= pb.max() + gap or pb.min() >= pa.max() + gap:
                return True
    return False


def _draw_poses(scene: Scene, rng: np.random.Generator, n: int) -> list[tuple[float, float, float]]:
    """One try at ``n`` block poses (x, y, yaw) by rejection sampling; fewer if it fails."""
    r = scene.block_side * math.sqrt(2) / 2
    placed: list[tuple[float, float, float]] = []
    outlines: list[np.ndarray] = []
    for _ in range(100 * n):
        x, y = rng.uniform(*scene.region_x), rng.uniform(*scene.region_y)
        if not _in_region(scene, x, y):
            continue
        yaw = math.nan  # circles: drawn with the block's other draws (the seeds' old worlds)
        if scene.packing == "squares":
            yaw = math.atan2(y, x) + math.radians(rng.uniform(*scene.yaw_deg))
            sq = _square(x, y, yaw, scene.block_side / 2)
            ok = all(
                math.hypot(x - px, y - py) >= 2 * r + scene.min_gap
                or squares_apart(sq, o, scene.min_gap)
                for (px, py, _), o in zip(placed, outlines, strict=True)
            )
        else:
            sq = np.zeros((0, 2))
            ok = all(math.hypot(x - px, y - py) >= 2 * r + scene.min_gap for px, py, _ in placed)
        if ok:
            placed.append((x, y, yaw))
            outlines.append(sq)
            if len(placed) == n:
                break
    return placed


def make_world(scene: Scene, seed: int, *, max_tries: int = 2000) -> World:
    """Draw a world from a scene: block count, classes, non-overlapping poses, paints.

    Placement is rejection sampling in the region (box, and the polar limits when given):
    with ``packing = "circles"`` on the circumscribed circles, so blocks never touch
    whatever their yaw; with ``"squares"`` on the blocks' outlines, ``min_gap`` apart (0:
    they may touch). Deterministic for a given seed.
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(scene.block_count[0], scene.block_count[1] + 1))
    placed: list[tuple[float, float, float]] = []
    for _attempt in range(max_tries // 100):
        placed = _draw_poses(scene, rng, n)
        if len(placed) == n:
            break
    else:
        raise PlacementError(
            f"{scene.path}: could not place {n} blocks of {scene.block_side} m with gap "
            f"{scene.min_gap} m in x {scene.region_x}, y {scene.region_y}"
        )
    blocks = []
    # Cycle through the classes before repeating, so small worlds still show variety.
    labels = list(rng.permutation(scene.classes))
    for i, (x, y, yaw) in enumerate(placed):
        label = labels[i % len(labels)]
        if math.isnan(yaw):
            yaw = math.atan2(y, x) + math.radians(rng.uniform(*scene.yaw_deg))
        blocks.append(
            Block(
                id=i,
                label=str(label),
                side=scene.block_side,
                fiducial_side=scene.fiducial_side,
                fiducial_inset=scene.fiducial_inset,
                T_world_block=block_pose(x, y, yaw, scene.block_side),
                paint_bgr=_PAINTS[int(rng.integers(len(_PAINTS)))],
                texture_seed=int(rng.integers(1 << 31)),
                fiducial_color_bgr=scene.fiducial_color,
                face=scene.face_of(str(label)),
            )
        )
    return World(scene=scene, blocks=blocks, bins=scene.bins)


def _moved(b: Block, xy: np.ndarray, yaw: float) -> np.ndarray:
    return make_T(rot_z(yaw), [float(xy[0]), float(xy[1]), float(b.T_world_block[2, 3])])


def move_blocks(blocks: list[Block], motion: TableMotion, dt: float) -> None:
    """Carry the free blocks (not held, not in a bin, on the moving part) ``dt`` [s] on.

    A turntable turns them rigidly. On a belt the blocks furthest along go first, and a
    block that would run into one stopped ahead of it (at the end stop, or queued) goes only
    as far as it can without overlapping it (bisection on the step, to 1/256 of it).
    """
    free = [
        b for b in blocks
        if not b.held and b.in_bin is None and motion.carries(b.T_world_block[:2, 3])
    ]  # fmt: skip
    if motion.kind == "turntable":
        for b in free:
            b.T_world_block = _moved(b, *motion.advance(b.T_world_block[:2, 3], b.yaw, dt))
        return
    d = motion.direction
    free.sort(key=lambda b: -float(b.T_world_block[:2, 3] @ d))
    ahead: list[np.ndarray] = []
    for b in free:
        xy0, yaw = b.T_world_block[:2, 3].copy(), b.yaw
        xy1, _ = motion.advance(xy0, yaw, dt)

        def clear(s: float, xy0: np.ndarray = xy0, xy1: np.ndarray = xy1, b: Block = b) -> bool:
            xy = xy0 + s * (xy1 - xy0)
            sq = _square(float(xy[0]), float(xy[1]), b.yaw, b.side / 2)
            return all(squares_apart(sq, o, 0.0) for o in ahead)

        lo, hi = (1.0, 1.0) if clear(1.0) else (0.0, 1.0)
        for _ in range(8 if hi > lo else 0):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if clear(mid) else (lo, mid)
        xy = xy0 + lo * (xy1 - xy0)
        b.T_world_block = _moved(b, xy, yaw)
        ahead.append(block_outline(b))


class TableDriver:
    """Moves a world's blocks with the table's motion as a clock advances.

    The simulated rig subscribes :meth:`advance` to its :class:`~picker.clock.SimClock`;
    the HIL rig calls it from the emulator's motion steps and before each frame (its wall
    clock has no subscribers), so it is thread-safe. Nothing moves on a still table.
    """

    def __init__(self, world: World, clock: Clock) -> None:
        self.world, self.clock = world, clock
        self._t = clock.now()
        self._lock = threading.Lock()

    def advance(self) -> None:
        """Carry the blocks from the last call's time to the clock's now."""
        motion = self.world.scene.motion
        if motion is None:
            return
        with self._lock:
            t = self.clock.now()
            if t > self._t:
                move_blocks(self.world.blocks, motion, t - self._t)
                self._t = t
