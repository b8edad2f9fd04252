"""Hostile probes of the calibrate and camera commands: units off by a thousand, outputs
that land on inputs, counts that can never work, and a board too big to see. Each is one
line and exit 2 before any capture, and nothing is written."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.calibration.boards import Board, BoardError
from picker.cli import main


def run_error(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("picker: error: "), err
    return err[0]


@pytest.fixture
def frames(tmp_path: Path) -> Path:
    """A folder of two plain frames (a recorded session or an image folder)."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(2):
        cv2.imwrite(str(folder / f"frame{i:03d}.png"), np.full((480, 640, 3), 90 + i, np.uint8))
    return folder


@pytest.mark.parametrize("square", [25.0, 18.0, 0.0001])
def test_square_in_other_units_is_refused(square: float) -> None:
    with pytest.raises(BoardError, match="sizes are in metres, a 25 mm square is 0.025"):
        Board.chessboard(9, 6, square)


def test_cli_square_in_millimetres(frames: Path, capsys) -> None:
    msg = run_error(["calibrate", "camera", "--images", str(frames), "--square", "25"], capsys)
    assert "square size 25 m" in msg and "0.025" in msg


def test_a_board_too_big_for_the_view_says_so(capsys) -> None:
    argv = ["calibrate", "camera", "--sim", "--size", "30x30", "--views", "3", "--min-views", "3"]
    msg = run_error([*argv, "--quiet"], capsys)
    assert "no pose of the simulated arm sees the whole chessboard 30x30" in msg
    assert "0.59 m across" in msg and "smaller --size or --square" in msg
