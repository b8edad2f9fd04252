"""The options every ``picker calibrate`` command shares: the board, its destinations
checked before any capture, and the progress log."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from picker.cli.options import positive_float
from picker.fileio import check_destination, check_folder

__all__ = ["add_board_args", "board_from_args", "check_outputs", "progress_log"]


def board_from_args(args: argparse.Namespace, sim: bool):  # -> Board
    """The board the options describe (defaults: the simulator's board with ``sim``)."""
    from picker.calibration.boards import Board, parse_size
    from picker.cli._calibration_sources import SIM_CHARUCO, SIM_CHESSBOARD

    if args.pattern == "charuco":
        d_cols, d_rows, d_sq, d_mk = SIM_CHARUCO if sim else (7, 5, 0.025, 0.019)
        cols, rows = parse_size(args.size) if args.size else (d_cols, d_rows)
        return Board.charuco(cols, rows, args.square or d_sq, args.marker or d_mk, args.dictionary)
    d_cols, d_rows, d_sq = SIM_CHESSBOARD if sim else (9, 6, 0.025)
    cols, rows = parse_size(args.size) if args.size else (d_cols, d_rows)
    return Board.chessboard(cols, rows, args.square or d_sq)


def check_outputs(args: argparse.Namespace) -> None:
    """Destinations checked before the capture: a bad --out must not cost the views."""
    if args.out:
        check_destination(args.out, (".yaml", ".yml"), what="--out")
    if getattr(args, "save_images", None):
        check_folder(args.save_images, what="--save-images")


def progress_log(args: argparse.Namespace) -> Callable[[str], None]:
    """Progress lines to stderr, or nowhere with ``--quiet``."""
    from picker.cli._calibration_sources import stderr

    return stderr if not getattr(args, "quiet", False) else (lambda msg: None)


def add_board_args(p: argparse.ArgumentParser, default_help: str) -> None:
    """``--pattern --size --square --marker --dictionary``."""
    p.add_argument(
        "--pattern",
        choices=("chessboard", "charuco"),
        default="chessboard",
        help="board type (default chessboard)",
    )
    p.add_argument(
        "--size",
        help=f"COLSxROWS: chessboard inner corners, ChArUco squares. {default_help}",
    )
    p.add_argument(
        "--square",
        type=positive_float,
        help="square side [m] (default 0.025; --sim: 0.018)",
    )
    p.add_argument(
        "--marker",
        type=positive_float,
        help="ChArUco marker side [m] (default 0.019; --sim: 0.0135)",
    )
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ChArUco ArUco dictionary")
