"""Shared, cached rendered calibration sets (a simulated capture takes a few seconds).

``cached_sim_capture`` is :func:`picker.cli._calibration_sources.sim_capture` with a cache,
so tests that run ``picker calibrate ... --sim`` and tests that call the library share one
capture of the same board, views and seed (the CLI's defaults).
"""

from __future__ import annotations

from pathlib import Path

import cv2

from picker.calibration.boards import Board
from picker.cli import _calibration_sources as sources
from picker.cli._calibration_sources import SIM_CHARUCO, SIM_CHESSBOARD, SimSession

CHESSBOARD = Board.chessboard(*SIM_CHESSBOARD)
CHARUCO = Board.charuco(*SIM_CHARUCO)
_real_sim_capture = sources.sim_capture
_cache: dict[tuple, SimSession] = {}


def cached_sim_capture(board: Board, *, wanted: int, seed: int = 1, **kw: object) -> SimSession:
    save_to = kw.pop("save_to", None)  # not part of the capture: its frames are written below
    key = (
        board.describe(),
        wanted,
        seed,
        tuple(sorted((k, str(v)) for k, v in kw.items() if k != "log")),
    )
    if key not in _cache:
        _cache[key] = _real_sim_capture(board, wanted=wanted, seed=seed, **kw)
    save = sources.frame_saver(save_to)  # type: ignore[arg-type]
    for v in _cache[key].views if save is not None else ():
        save(v)
    return _cache[key]


def rendered_set(kind: str, views: int = 20, seed: int = 1) -> SimSession:
    """Views of a board on the table, taken by the simulated arm's wrist camera (the CLI's
    default capture for the chessboard)."""
    board = CHESSBOARD if kind == "chessboard" else CHARUCO
    return cached_sim_capture(board, wanted=views, seed=seed)


def write_set(session: SimSession, folder: Path, limit: int | None = None) -> list[Path]:
    """The set's frames (the first ``limit``) as PNGs in ``folder`` (view000.png ...)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for v in session.views[:limit]:
        p = folder / f"{v.record.name}.png"
        cv2.imwrite(str(p), v.image)
        paths.append(p)
    return paths
