"""The options every ``picker calibrate`` command shares: the board, its destinations
checked before any capture, and the progress log."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path

from picker.cli.options import positive_float
from picker.errors import OutputError
from picker.fileio import check_destination, check_folder

__all__ = [
    "add_board_args",
    "board_from_args",
    "check_not_an_input",
    "check_outputs",
    "progress_log",
]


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
    """Destinations checked before the capture: a bad --out must not cost the views, nor
    overwrite an input (the camera file, a pose file, the recorded frames)."""
    inputs = {
        "--calibration": getattr(args, "calibration", None),
        "--poses": getattr(args, "poses", None),
        "--images": getattr(args, "images", None),
    }
    if getattr(args, "live", False) or getattr(args, "sim", False):
        inputs["--device"] = getattr(args, "device", None) if args.live else None
    if getattr(args, "sim", False):
        from picker.paths import sim_camera_path

        inputs["the simulator's true camera"] = sim_camera_path()  # what --sim renders with
    if args.out:
        check_destination(args.out, (".yaml", ".yml"), what="--out")
        check_not_an_input(args.out, "--out", inputs)
    if getattr(args, "save_images", None):
        if not (args.live or args.sim):
            raise OutputError("--save-images keeps the frames of a --live or --sim capture")
        check_folder(args.save_images, what="--save-images")
        check_not_an_input(args.save_images, "--save-images", inputs, folder=True)


def check_not_an_input(
    out: str | Path, what: str, inputs: Mapping[str, str | Path | None], *, folder: bool = False
) -> None:
    """Refuse an output that is one of the inputs or, for a file, lies in an input folder
    (where it would overwrite a frame or a pose file, or be read as one next time).

    Args:
        out: the output file (or folder, with ``folder``).
        what: its option, for the message.
        inputs: option -> path (a file or a folder; None: not given).
        folder: ``out`` is a folder the command writes files into.

    Raises:
        OutputError: naming both options.
    """
    o = Path(out).resolve()
    for name, given in inputs.items():
        if given is None:
            continue
        i = Path(given).resolve()
        if o == i or (not folder and i.is_dir() and o.parent == i):
            raise OutputError(
                f"{what} {out}: would write among the inputs ({name} {given}); choose another place"
            )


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
