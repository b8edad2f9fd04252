"""Teach by showing: record s* from what the camera sees with the arm where it should be."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from picker.config import Matrix, TableSchema
from picker.errors import ConfigError
from picker.fiducials import FiducialConfig, extract
from picker.fileio import atomic_write_text
from picker.interfaces import Camera, Rig


def teach(camera: Camera, cfg: FiducialConfig) -> np.ndarray:
    """The fiducial square seen now (4 x 2 px, ``order_corners`` order): the taught s*.

    Raises:
        ConfigError-free PickerError from alignment if no complete square is in view.
    """
    from picker.visual_servo.align import AlignError

    # measured as the alignment loop measures (AlignConfig.undistort_centroids), so that
    # the taught s* and the features it is compared with agree
    from picker.visual_servo.align_result import AlignConfig

    lens = camera.model if AlignConfig.undistort_centroids else None
    square = extract(camera.read().image, cfg, camera=lens)
    if square is None:
        raise AlignError("teach: no complete fiducial square (4 red corners) in view")
    return square.corners_px


def teach_at_planned_pose(
    rig: Rig, square_side: float, settle_s: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """Move to the planned desired pose above the block nearest the image centre, then
    teach what the camera sees there.

    Args:
        rig: the arm and camera.
        square_side: the block's fiducial square (adjacent fiducial centres) [m].
        settle_s: wait after the move [s].

    Returns:
        the taught s* (4 x 2 px) and the joint angles it was taught at [rad].

    Raises:
        AlignError: no complete fiducial square in view (before or after the move).
        UnreachableError: no reachable desired pose above the block.
    """
    from picker.visual_servo.align import AlignConfig, Aligner
    from picker.visual_servo.features import normalized_from_pixels

    aligner = Aligner.from_rig(rig, AlignConfig(square_side=square_side))
    square = aligner.acquire(rig.camera.read())
    xy = normalized_from_pixels(rig.camera_model, square.corners_px)
    plan = aligner.plan(xy, rig.arm.read_positions())
    rig.arm.move_to(plan.q, timeout=10.0)
    rig.clock.sleep(settle_s)
    return teach(rig.camera, aligner.fcfg), rig.arm.read_positions()


def save_taught(path: str | Path, pixels_px: np.ndarray, **meta: object) -> None:
    doc = {"s_star_px": np.round(pixels_px, 4).tolist(), **meta}
    atomic_write_text(path, json.dumps(doc, indent=1) + "\n", backup=True)


def load_taught(path: str | Path) -> np.ndarray:
    """s* pixels (4 x 2) from a file written by ``picker servo teach``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, "is a folder, not a file" if path.is_dir() else "file not found")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(path, f"not valid JSON: {e}") from None
    return np.array(TAUGHT_SCHEMA.check(doc, path)["s_star_px"])


#: A taught file: the four pixels, and what ``save_taught`` records beside them.
TAUGHT_SCHEMA = TableSchema({"s_star_px": Matrix(4, 2)}, open=True)
