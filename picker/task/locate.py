"""Where the detected blocks are on the table, from one survey frame.

Each detection box is paired with the complete fiducial square inside it (if one is): the
square's pose (IPPE from its four corners) through the controller's arm model gives the
block's position and yaw. Without a square (fiducials hidden, block cut by the image
border) the box centre's ray is cut with the plane of the blocks' top faces, and the yaw is
unknown. Positions are in the arm's base frame, which is the world frame of the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from picker.camera import CameraModel
from picker.detection.detection import Detection
from picker.fiducials import Corners, FiducialConfig, find_squares
from picker.kinematics import ArmModel
from picker.visual_servo.depth import square_pose
from picker.visual_servo.features import normalized_from_pixels


@dataclass
class Sighting:
    """One block seen in a survey frame.

    Attributes:
        xy: block centre on the table, base frame [m].
        yaw: edge direction about z, modulo 90 deg, in [-45, 45) deg [rad]; None if unknown.
        from_square: the estimate came from the block's fiducial square (else the box ray).
        t: when the frame was taken [s, the rig's clock] (on a moving table, where the
            block was then: :mod:`picker.task.moving`).
    """

    label: str
    score: float
    box_px: tuple[float, float, float, float]
    xy: np.ndarray
    yaw: float | None
    from_square: bool
    t: float = 0.0


def _inside(box: tuple[float, float, float, float], p: np.ndarray) -> bool:
    return box[0] <= p[0] <= box[2] and box[1] <= p[1] <= box[3]


def wrap_quarter(angle: float) -> float:
    """An angle modulo 90 deg, in [-45, 45) deg [rad] (a square's edges look alike).

    Example:
        >>> round(math.degrees(wrap_quarter(math.radians(80.0))), 6)
        -10.0
    """
    q = math.pi / 2
    return (angle + q / 2) % q - q / 2


def locate(
    detections: list[Detection],
    image: np.ndarray,
    q: np.ndarray,
    model: ArmModel,
    camera: CameraModel,
    fiducials: FiducialConfig,
    square_side: float,
    block_side: float,
    t: float = 0.0,
) -> list[Sighting]:
    """Table positions of the detected blocks seen with the arm at ``q``, at time ``t``."""
    T_base_camera = model.fk(q, "camera")
    squares = find_squares(image, fiducials, camera)
    # Pair boxes and squares nearest first: a box may hold a neighbour's square too.
    pairs = []
    for di, d in enumerate(detections):
        x0, y0, x1, y1 = d.box_px
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        reach = 0.3 * float(np.hypot(x1 - x0, y1 - y0))
        for si, sq in enumerate(squares):
            c = sq.corners_px.mean(axis=0)
            dist = float(np.linalg.norm(c - centre))
            if dist <= reach and all(_inside(d.box_px, p) for p in sq.corners_px):
                pairs.append((dist, di, si))
    square_of: dict[int, int] = {}
    taken: set[int] = set()
    for _, di, si in sorted(pairs):
        if di not in square_of and si not in taken:
            square_of[di] = si
            taken.add(si)
    out = []
    for di, d in enumerate(detections):
        sighting = None
        if di in square_of:
            sighting = _from_square(d, squares[square_of[di]], T_base_camera, camera, square_side)
        if sighting is None and not _cut(d.box_px, camera, border_px=3.0):
            # a box cut by the image border is not centred on its block: no estimate
            x0, y0, x1, y1 = d.box_px
            centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            sighting = _from_ray(d, centre, T_base_camera, camera, block_side)
        if sighting is not None:
            sighting.t = t
            out.append(sighting)
    return out


def _cut(box: tuple[float, float, float, float], camera: CameraModel, border_px: float) -> bool:
    x0, y0, x1, y1 = box
    w, h = camera.width, camera.height
    return x0 < border_px or y0 < border_px or x1 > w - 1 - border_px or y1 > h - 1 - border_px


def _from_square(
    d: Detection, sq: Corners, T_base_camera: np.ndarray, camera: CameraModel, side: float
) -> Sighting | None:
    try:
        T_c_sq = square_pose(normalized_from_pixels(camera, sq.corners_px), side)
    except ValueError:
        return None
    T = T_base_camera @ T_c_sq
    yaw = wrap_quarter(math.atan2(T[1, 0], T[0, 0]))
    return Sighting(d.label, d.score, d.box_px, T[:2, 3].copy(), yaw, True)


def _from_ray(
    d: Detection, centre: np.ndarray, T_base_camera: np.ndarray, camera: CameraModel, z: float
) -> Sighting | None:
    try:
        x, y = normalized_from_pixels(camera, centre[None])[0]
    except ValueError:
        return None
    ray = T_base_camera[:3, :3] @ np.array([x, y, 1.0])
    o = T_base_camera[:3, 3]
    if ray[2] >= -1e-6:
        return None  # looking up or along the table
    t = (z - o[2]) / ray[2]
    p = o + t * ray
    return Sighting(d.label, d.score, d.box_px, p[:2].copy(), None, False)


def merge(sightings: list[Sighting], radius: float) -> list[Sighting]:
    """One sighting per block: sightings within ``radius`` [m] of each other are the same
    block, whatever their labels (the square-based, highest-scoring one is kept)."""
    ranked = sorted(sightings, key=lambda s: (not s.from_square, -s.score))
    kept: list[Sighting] = []
    for s in ranked:
        # a box ray is less certain than a square's pose: it merges from further away
        r = radius if s.from_square else 1.5 * radius
        if all(np.linalg.norm(s.xy - k.xy) > r for k in kept):
            kept.append(s)
    return kept
