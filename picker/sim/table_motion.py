"""A moving table: a turntable or a belt that carries the blocks (the scene's ``[motion]``).

Two kinds, each at ``speed`` [m/s]:

* ``turntable``: a disc of ``radius`` about ``centre`` turning at ``omega = speed / radius``
  (``speed`` is its rim's; ``turn`` ``"ccw"`` seen from above, or ``"cw"``). A block whose
  centre is on the disc turns with it, rigidly: its centre on a circle about ``centre``, its
  yaw by the same angle. Blocks off the disc stay put. The disc must lie on the table, clear
  of every bin, and within the arm's reach (a block on it is carried everywhere on it).
* ``belt``: the whole table top outside the bins runs along ``bearing_deg`` (from the world
  x axis). A block stops at the end stop: where its centre is ``end`` [m] along that
  direction from the base (default: the block region's far corner, so that every block
  stays where the arm can reach), or where it meets a block stopped ahead of it (blocks
  queue; none is ever removed).

Held blocks and blocks in a bin never move. :meth:`TableMotion.advance` is the kinematics
(what the simulator does and what the task predicts with); the world applies it to its
blocks with the end stop's queue (:func:`picker.sim.world.move_blocks`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from picker.config import Num, Pair, Str, TableSchema, config_error

#: The scene file's ``[motion]`` table (absent: a still table).
MOTION_SCHEMA = TableSchema(
    {
        "kind": Str(choices=("turntable", "belt")),
        "speed": Num(ge=0, le=0.5),  # m/s: a desk table, not a conveyor line
        "centre": Pair(Num(ge=-5, le=5), ordered=False, names=("x", "y"), default=None),
        "radius": Num(gt=0, le=5, default=None),
        "turn": Str(choices=("ccw", "cw"), default=None),
        "bearing_deg": Num(ge=-180, le=180, default=None),
        "end": Num(ge=-5, le=5, default=None),
    },
    default=None,
)

_ONLY = {"turntable": ("centre", "radius", "turn"), "belt": ("bearing_deg", "end")}
_NEEDS = {"turntable": ("centre", "radius"), "belt": ("bearing_deg",)}


@dataclass(frozen=True)
class TableMotion:
    """How the table carries its blocks (module docstring); SI units, angles in radians.

    Attributes:
        kind: ``"turntable"`` or ``"belt"``.
        speed: the rim's speed (turntable) or the belt's [m/s].
        centre: the disc's centre (x, y) [m] (turntable).
        radius: the disc's radius [m] (turntable).
        clockwise: the disc turns clockwise seen from above (turntable).
        bearing: the belt's direction from the world x axis [rad].
        end: the end stop: a block's centre at most this far along the belt [m].
    """

    kind: str
    speed: float
    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = math.inf
    clockwise: bool = False
    bearing: float = 0.0
    end: float = math.inf

    @property
    def omega(self) -> float:
        """The turntable's signed angular rate about +z [rad/s] (0 for a belt)."""
        if self.kind != "turntable":
            return 0.0
        w = self.speed / self.radius
        return -w if self.clockwise else w

    @property
    def direction(self) -> np.ndarray:
        """The belt's unit direction (x, y)."""
        return np.array([math.cos(self.bearing), math.sin(self.bearing)])

    def carries(self, xy: np.ndarray) -> bool:
        """Whether a block centred at ``xy`` is on the moving part (the disc, or the belt)."""
        if self.kind == "belt":
            return True
        return math.hypot(xy[0] - self.centre[0], xy[1] - self.centre[1]) <= self.radius

    def velocity(self, xy: np.ndarray) -> np.ndarray:
        """The table's velocity under the point ``xy`` [m/s] (a belt's stopped at its end)."""
        xy = np.asarray(xy, float)
        if not self.carries(xy):
            return np.zeros(2)
        if self.kind == "turntable":
            r = xy - np.array(self.centre)
            return self.omega * np.array([-r[1], r[0]])
        if float(xy @ self.direction) >= self.end - 1e-12:
            return np.zeros(2)
        return self.speed * self.direction

    def advance(self, xy: np.ndarray, yaw: float, dt: float) -> tuple[np.ndarray, float]:
        """Where a lone block at ``xy`` with ``yaw`` is ``dt`` [s] later (no queue).

        Turntable: rotation by ``omega dt`` about the centre (exact for any ``dt``). Belt:
        ``speed dt`` along the direction, stopped at ``end``.

        Example:
            >>> m = TableMotion("belt", 0.01, end=0.25)
            >>> m.advance(np.array([0.2, 0.0]), 0.0, 10.0)[0].round(3).tolist()
            [0.25, 0.0]
        """
        xy = np.asarray(xy, float)
        if dt <= 0 or not self.carries(xy):
            return xy.copy(), yaw
        if self.kind == "turntable":
            a = self.omega * dt
            c, s = math.cos(a), math.sin(a)
            r = xy - np.array(self.centre)
            return np.array(self.centre) + np.array(
                [c * r[0] - s * r[1], s * r[0] + c * r[1]]
            ), yaw + a
        d = self.direction
        along = float(xy @ d)
        step = max(0.0, min(self.speed * dt, self.end - along))
        return xy + step * d, yaw


def parse_motion(path: Path, doc: dict[str, Any] | None) -> TableMotion | None:
    """The checked ``[motion]`` table as a :class:`TableMotion` (None: no table, or speed 0).

    Raises:
        ConfigError: a key of the other kind, or one its kind needs is missing (naming the
            file and the key).
    """
    if doc is None:
        return None
    kind = doc["kind"]
    for other, keys in _ONLY.items():
        for k in keys:
            if other != kind and doc[k] is not None:
                raise config_error(path, f"motion.{k}", f"only for a {other}, not a {kind}")
    for k in _NEEDS[kind]:
        if doc[k] is None:
            raise config_error(path, f"motion.{k}", f"missing: a {kind} needs {k}")
    if doc["speed"] == 0:
        return None
    if kind == "turntable":
        return TableMotion(
            kind, doc["speed"], tuple(doc["centre"]), doc["radius"], doc["turn"] == "cw"
        )
    end = math.inf if doc["end"] is None else doc["end"]
    return TableMotion(kind, doc["speed"], bearing=math.radians(doc["bearing_deg"]), end=end)


def check_motion(
    path: Path,
    motion: TableMotion,
    corners: np.ndarray,
    table_size: tuple[float, float],
    bins: tuple[Any, ...],
    reach: float,
) -> TableMotion:
    """The motion checked against the scene's layout; a belt's default end stop filled in.

    Args:
        corners: the block region's corners (x, y), 4 x 2 [m].
        bins: the scene's bins (``center``, ``size``, ``name``).
        reach: how far from the base the arm reaches a block [m].

    Raises:
        ConfigError: a disc off the table, over a bin or out of reach; an end stop out of
            reach or short of the block region.
    """
    if motion.kind == "belt":
        d = motion.direction
        far = float(np.max(corners @ d))
        end = far if math.isinf(motion.end) else motion.end
        # a block queued at the end stop lies across the region's width
        side = float(np.max(np.abs(corners @ np.array([-d[1], d[0]]))))
        if math.hypot(max(end, 0.0), side) > reach:
            raise config_error(
                path, "motion.end", f"a block at the end stop ({end:.3f} m along the belt) "
                f"would be {math.hypot(max(end, 0.0), side):.3f} m from the base, beyond the "
                f"reach of the arm ({reach:.3f} m at most)",
            )  # fmt: skip
        if end < float(np.min(corners @ motion.direction)):
            raise config_error(
                path, "motion.end", f"the end stop at {end:.3f} m lies behind the whole block "
                "region: every block would start past it",
            )  # fmt: skip
        return TableMotion(motion.kind, motion.speed, bearing=motion.bearing, end=end)
    c, r = np.array(motion.centre), motion.radius
    half = np.array(table_size) / 2
    if np.any(np.abs(c) + r > half):
        raise config_error(
            path, "motion.radius", f"the turntable (radius {r} m about ({c[0]:.3f}, {c[1]:.3f}) m) "
            f"does not lie on the {table_size[0]} x {table_size[1]} m table",
        )  # fmt: skip
    if float(np.hypot(*c)) + r > reach:
        raise config_error(
            path, "motion.radius", f"the turntable reaches {np.hypot(*c) + r:.3f} m from the "
            f"base, beyond the reach of the arm ({reach:.3f} m at most)",
        )  # fmt: skip
    for b in bins:
        near = np.clip(
            c, np.array(b.center) - np.array(b.size) / 2, np.array(b.center) + np.array(b.size) / 2
        )
        if float(np.hypot(*(near - c))) < r:
            raise config_error(
                path, "motion.radius", f"the turntable (radius {r} m) runs under the bin "
                f"{b.name!r}: a placed block would turn with it",
            )  # fmt: skip
    return motion
