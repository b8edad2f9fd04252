"""Bin slots: where in its bin each block goes, and how many blocks a bin holds.

A bin's floor is cut into a grid of slots, each wide enough for a block turned up to
:data:`SLOT_TURN_DEG` from the bin's axes (a square of side ``s`` turned by ``a`` spans
``s (cos a + sin a)``): the jaws hold a block within the yaw tolerance of themselves, and
the 4-joint arm's waist turns the jaws by the bin's bearing. Along an axis of length ``L``
fit ``n = floor((L - e) / e) + 1`` slots of span ``e``, spread evenly so that the room left
over is shared between them. The slots are filled far apart first (each the farthest from
those filled), so a block set down a little off its slot has the most room around it.
A bin's capacity is its slot count, or the scene's ``capacity`` when that is smaller; a
block for a full bin is reported (never put on another).
"""

from __future__ import annotations

import math

import numpy as np

from picker.errors import PickerError
from picker.task.config import BinPlace
from picker.task.locate import wrap_quarter

#: The largest turn of a placed block from its bin's axes that the slots leave room for.
SLOT_TURN_DEG = 25.0


class BinFullError(PickerError):
    """A block was to go into a bin whose every slot is taken."""


def slot_span(side: float, turn_deg: float = SLOT_TURN_DEG) -> float:
    """Width [m] a block of ``side`` takes along a bin axis when turned up to ``turn_deg``."""
    a = math.radians(turn_deg)
    return side * (math.cos(a) + math.sin(a))


def bin_slots(
    bin_: BinPlace, side: float, turn_deg: float = SLOT_TURN_DEG
) -> list[tuple[float, float]]:
    """The bin's slot centres [m, base frame], in the order they are filled.

    Example:
        >>> b = BinPlace("cat bin", "cat", (0.06, 0.2), (0.08, 0.08))
        >>> [tuple(round(v, 3) for v in xy) for xy in bin_slots(b, 0.03)]
        [(0.04, 0.18), (0.08, 0.22), (0.04, 0.22), (0.08, 0.18)]
    """
    e = slot_span(side, turn_deg)
    axes = []
    for c, length in zip(bin_.center, bin_.size, strict=True):
        if length < side:
            return []
        n = int(math.floor(max(0.0, length - e) / e + 1e-9)) + 1
        half = max(0.0, length - e) / 2 if n > 1 else 0.0
        axes.append(np.linspace(c - half, c + half, n))
    grid = [(float(x), float(y)) for x in axes[0] for y in axes[1]]
    return _far_first(grid)


def _far_first(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    if not points:
        return []
    order, left = [points[0]], points[1:]
    while left:
        d = [min(math.dist(p, q) for q in order) for p in left]
        order.append(left.pop(int(np.argmax(d))))
    return order


def capacity(bin_: BinPlace, side: float) -> int:
    """How many blocks of ``side`` the bin holds: its slots, or fewer if the scene says so."""
    n = len(bin_slots(bin_, side))
    return n if bin_.capacity is None else min(n, bin_.capacity)


def full_reason(bin_: BinPlace, side: float) -> str:
    """The report's reason for a block whose bin is full."""
    n = capacity(bin_, side)
    return f"{bin_.name} is full ({n} slot{'' if n == 1 else 's'})"


def slot(bin_: BinPlace, side: float, k: int) -> tuple[float, float]:
    """Where the ``k``-th block (from 0) into the bin goes.

    Raises:
        BinFullError: the bin holds fewer than ``k + 1`` blocks.
    """
    if k >= capacity(bin_, side):
        raise BinFullError(f"no slot for another block: {full_reason(bin_, side)}")
    return bin_slots(bin_, side)[k]


def place_yaw(jaw_yaw: float) -> float:
    """The jaw yaw [rad] to set a held block down at: square to the bin's axes (bins lie
    along the table's x and y), the quarter turn nearest the jaws now.

    The grasp set the jaws on the block's faces, so squaring the jaws squares the block,
    which is what the slots leave room for. A 4-joint arm cannot choose (its waist sets
    the yaw at the slot) and ignores this.
    """
    return jaw_yaw - wrap_quarter(jaw_yaw)
