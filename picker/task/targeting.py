"""Where exactly the task reaches: the square to align on, the grasp pose, the bin slot.

The grasp pose comes from the aligned image: the rays through the four fiducials are cut
with the plane of the blocks' top faces (known from the table, so an error in the focal
length does not move the grasp, only an error in the camera mount does), the square's
edges give the block's yaw, and the approach is straight down.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from picker.camera import CameraModel
from picker.detection.detection import Detection, box_iou
from picker.fiducials import Corners
from picker.kinematics import ArmModel
from picker.task.bins import slot
from picker.task.config import BinPlace
from picker.task.feasibility import grasp_yaw, tool_yaw
from picker.task.locate import wrap_quarter
from picker.task.motion import tool_down
from picker.visual_servo.align import AlignError, AlignStep
from picker.visual_servo.features import normalized_from_pixels


def choose_near(
    model: ArmModel, camera: CameraModel, q: np.ndarray, xy: tuple[float, float], side: float
) -> Callable[[list[Corners]], Corners]:
    """Of the squares in view, the one nearest where the block at ``xy`` should appear.

    A square further than one block side (in pixels at that distance) is another block:
    the chooser then raises :class:`AlignError` (the block is not where it was seen).
    """
    T_c_b = np.linalg.inv(model.fk(q, "camera"))
    p = T_c_b @ np.array([xy[0], xy[1], side, 1.0])
    uv = camera.project(p[:3][None])[0] if p[2] > 0 else np.array([camera.cx, camera.cy])
    if not np.all(np.isfinite(uv)):
        uv = np.array([camera.cx, camera.cy])
    gate = camera.fx * side / max(float(p[2]), 1e-3)

    def choose(squares: list[Corners]) -> Corners:
        dist = [float(np.linalg.norm(s.corners_px.mean(axis=0) - uv)) for s in squares]
        i = int(np.argmin(dist))
        if dist[i] > gate:
            raise AlignError(
                f"the block is not where it was seen (nearest square {dist[i]:.0f} px away)"
            )
        return squares[i]

    return choose


def grasp_pose(model: ArmModel, camera: CameraModel, step: AlignStep, side: float) -> np.ndarray:
    """``T_base_tool`` that grasps the block aligned in ``step`` (see the module docstring)."""
    T_bc = model.fk(step.q, "camera")
    xy = normalized_from_pixels(camera, step.features_px)
    rays = (T_bc[:3, :3] @ np.column_stack([xy, np.ones(4)]).T).T
    o = T_bc[:3, 3]
    pts = o + ((side - o[2]) / rays[:, 2])[:, None] * rays
    centre = pts.mean(axis=0)
    edge = pts[1] - pts[0]
    block_yaw = wrap_quarter(math.atan2(edge[1], edge[0]))
    yaw = grasp_yaw(block_yaw, tool_yaw(model.fk(step.q, "tool")))
    return tool_down(centre[0], centre[1], side / 2, yaw)


def label_at(
    detections: list[Detection], corners_px: np.ndarray, scale: float, min_iou: float = 0.5
) -> str | None:
    """The class of the detection whose box is the block of this fiducial square, if any.

    The block's outline is the square's corners pushed out from its centre by ``scale``
    (block side / square side; close above the block the perspective is nearly affine). The
    detection whose box overlaps that outline's box most (IoU >= ``min_iou``) names the
    block. The best-*scoring* box holding the square's centre is not it on a crowded table:
    one box over two touching blocks holds it too, and may score higher.

    Args:
        detections: the detector's boxes in the frame.
        corners_px: the aligned fiducial square's corners, 4 x 2 [px].
        scale: block side / fiducial square side (> 1).
        min_iou: the least overlap that counts as the same block.

    Example:
        >>> sq = np.array([[90.0, 90], [110, 90], [110, 110], [90, 110]])
        >>> wide = Detection((80, 80, 160, 120), "bird", 0.95)  # over two blocks
        >>> own = Detection((84, 84, 116, 116), "cat", 0.90)
        >>> label_at([wide, own], sq, scale=1.5)
        'cat'
    """
    c = corners_px.mean(axis=0)
    outline = c + (corners_px - c) * scale
    expected = (*outline.min(axis=0), *outline.max(axis=0))
    best, best_iou = None, min_iou
    for d in detections:
        iou = box_iou(d.box_px, expected)
        if iou >= best_iou:
            best, best_iou = d, iou
    return best.label if best is not None else None


def bin_slot(bin_: BinPlace, side: float, k: int) -> tuple[float, float]:
    """Where in the bin the ``k``-th block goes: its ``k``-th slot (:mod:`picker.task.bins`).

    Raises:
        BinFullError: every slot is taken (the plan leaves such blocks out; see plan.py).

    Example:
        >>> b = BinPlace("cat bin", "cat", (0.06, 0.2), (0.08, 0.08))
        >>> [tuple(round(v, 3) for v in bin_slot(b, 0.03, k)) for k in range(2)]
        [(0.04, 0.18), (0.08, 0.22)]
    """
    return slot(bin_, side, k)
