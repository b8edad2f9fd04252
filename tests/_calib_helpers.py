"""Shared, cached rendered calibration sets (a simulated capture takes a few seconds)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cv2

from picker.calibration.boards import Board
from picker.cli._calibration_sources import SIM_CHARUCO, SIM_CHESSBOARD, SimSession, sim_capture

CHESSBOARD = Board.chessboard(*SIM_CHESSBOARD)
CHARUCO = Board.charuco(*SIM_CHARUCO)


@lru_cache(maxsize=4)
def rendered_set(kind: str, views: int = 14, seed: int = 1) -> SimSession:
    """Views of a board on the table, taken by the simulated arm's wrist camera."""
    board = CHESSBOARD if kind == "chessboard" else CHARUCO
    return sim_capture(board, wanted=views, seed=seed)


def write_set(session: SimSession, folder: Path) -> list[Path]:
    """The set's frames as PNGs in ``folder`` (view000.png ...)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for v in session.views:
        p = folder / f"{v.record.name}.png"
        cv2.imwrite(str(p), v.image)
        paths.append(p)
    return paths
