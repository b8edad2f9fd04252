"""What a detector returns for one block (no torch here: the task, its ground-truth
detector and the tests use it without loading a network)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Detection:
    """One detected block: ``box_px`` (x0, y0, x1, y1) in frame pixels, class, score 0-1."""

    box_px: tuple[float, float, float, float]
    label: str
    score: float
