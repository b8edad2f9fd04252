"""A block's label box from its own fiducial square: square -> pose -> outline -> box.

The four fiducials of a block form a square of known side centred on its top face, edges
along the block's (:mod:`picker.sim.world`). IPPE on the square's corners
(:func:`~picker.visual_servo.depth.square_pose`, through the calibrated camera) gives the
top face's pose in the camera frame; the cube's 8 corners placed from it and projected
through the same camera model give the block's outline, and its extent, clipped to the
image, is the label box (pixel edges, as the synthetic labels). No arm kinematics enter:
a mount error does not move the box.

The share of the outline inside the image (and not under a nearer block's outline), and
the same for the square the class glyph (or face photo) is painted in, decide ``ignore``
(COCO ``iscrowd``) by the synthetic labels' own rule,
:func:`picker.detection.synth.label_ignored`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from picker.camera import CameraModel
from picker.detection.config import Randomisation
from picker.detection.synth import label_ignored
from picker.fiducials import Corners, FiducialConfig, find_squares
from picker.geometry import transform_points
from picker.sim.scene import Scene
from picker.sim.world import Block
from picker.visual_servo.align_result import fiducial_square_side
from picker.visual_servo.depth import square_pose

__all__ = ["BlockShape", "SelfLabel", "label_squares", "outline_at", "outline_label"]


@dataclass(frozen=True)
class BlockShape:
    """A scene's block geometry in the block frame (top-face centre, z out of the top).

    Attributes:
        side: cube side [m].
        square_side: distance between adjacent fiducial centres [m].
        corners: the 8 cube corners, 8 x 3 [m].
        glyph: the 4 corners of the glyph's (or face photo's) square, 4 x 3 [m].
    """

    side: float
    square_side: float
    corners: np.ndarray
    glyph: np.ndarray

    @staticmethod
    def from_scene(scene: Scene) -> BlockShape:
        """The shape the scene's blocks have (the simulator's own ``Block`` geometry)."""
        b = Block(0, "", scene.block_side, scene.fiducial_side, scene.fiducial_inset,
                  np.eye(4), (0, 0, 0), 0)  # fmt: skip
        sq = fiducial_square_side(scene.block_side, scene.fiducial_side, scene.fiducial_inset)
        return BlockShape(scene.block_side, sq, b.corners_block(), b.glyph_corners_block())


@dataclass
class SelfLabel:
    """One block labelled from its square.

    Attributes:
        box: (x0, y0, x1, y1) px, pixel edges, clipped to the image.
        visible: share of the outline inside the image and not under a nearer block.
        glyph_visible: the same for the glyph's square.
        T_camera_block: the top face's pose in the camera frame (IPPE).
        label: the class (None: not known, left unlabelled).
        ignore: COCO iscrowd by the synthetic labels' rule.
    """

    box: tuple[float, float, float, float]
    visible: float
    glyph_visible: float
    T_camera_block: np.ndarray
    hull: np.ndarray
    label: str | None = None
    ignore: bool = False


def _hull(camera: CameraModel, T: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, bool] | None:
    """The convex hull (K x 2 float32, distorted px) of the points' images, and whether it
    is whole. A point past the lens model's fold projects nowhere; it lies outside the
    image, and its pinhole image (further out still) stands in for it: the hull is then
    not whole. None when a point is behind the camera."""
    P = transform_points(T, pts)
    if np.any(P[:, 2] <= 0):
        return None
    px = camera.project(P)
    bad = ~np.isfinite(px).all(axis=1)
    if bad.any():
        px[bad] = P[bad, :2] / P[bad, 2:3] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    return cv2.convexHull(px.astype(np.float32)).reshape(-1, 2), not bad.any()


def _area(poly: np.ndarray) -> float:
    return float(cv2.contourArea(poly.astype(np.float32))) if len(poly) >= 3 else 0.0


def _in_image(poly: np.ndarray, w: int, h: int) -> float:
    """Share of a convex polygon's area inside the w x h image."""
    full = _area(poly)
    if full <= 0:
        return 0.0
    rect = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    inter, _ = cv2.intersectConvexConvex(poly.astype(np.float32), rect)
    return max(0.0, min(1.0, float(inter) / full))


def outline_label(sq: Corners, camera: CameraModel, shape: BlockShape) -> SelfLabel | None:
    """The block's outline box from its square (see the module docstring); None when IPPE
    fails or a corner is behind the camera."""
    try:
        T = square_pose(camera.normalize(sq.corners_px), shape.square_side)
    except ValueError:
        return None
    # The corner order fixes the square frame only up to its symmetries: the top face's
    # normal must point at the camera (the block stands below its top face).
    if float(T[:3, 2] @ T[:3, 3]) > 0:
        T = T @ np.diag([1.0, -1.0, -1.0, 1.0])
    return outline_at(T, camera, shape)


def outline_at(T: np.ndarray, camera: CameraModel, shape: BlockShape) -> SelfLabel | None:
    """The outline label of a block whose top face is at ``T`` (``T_camera_block``); None
    when it is not in the frame or a corner is behind the camera."""
    found, found_glyph = _hull(camera, T, shape.corners), _hull(camera, T, shape.glyph)
    if found is None or found_glyph is None:
        return None
    (hull, whole), (glyph, glyph_whole) = found, found_glyph
    w, h = camera.width, camera.height
    x0, y0 = hull.min(axis=0)
    x1, y1 = hull.max(axis=0)
    box = (max(float(x0), 0.0), max(float(y0), 0.0), min(float(x1), w), min(float(y1), h))
    if box[2] <= box[0] or box[3] <= box[1]:
        return None
    visible = _in_image(hull, w, h) if whole else 0.0  # past the fold: cut, not measured
    glyph_visible = _in_image(glyph, w, h) if glyph_whole else 0.0
    return SelfLabel(box, visible, glyph_visible, T, hull)


def _hidden_by(lab: SelfLabel, nearer: list[SelfLabel]) -> float:
    """Share of ``lab``'s outline under the outlines of nearer blocks (capped at 1)."""
    full = _area(lab.hull)
    if full <= 0:
        return 0.0
    covered = 0.0
    for other in nearer:
        inter, _ = cv2.intersectConvexConvex(lab.hull, other.hull)
        covered += max(0.0, float(inter))
    return min(1.0, covered / full)


def label_squares(
    image: np.ndarray,
    camera: CameraModel,
    shape: BlockShape,
    fiducials: FiducialConfig,
    rand: Randomisation,
) -> list[SelfLabel]:
    """Every block whose square is found in ``image``, its box and ``ignore`` (classes not
    set: see :mod:`picker.detection.collect`).

    Args:
        image: the frame, BGR, at the camera model's size.
        camera: the calibrated camera model the frame was taken with.
        shape: the scene's block geometry.
        fiducials: square-finding settings.
        rand: the scene's ``[detector]`` table (its label-rule thresholds).
    """
    labels = []
    for sq in find_squares(image, fiducials, camera):
        lab = outline_label(sq, camera, shape)
        if lab is not None:
            labels.append(lab)
    dist = [float(np.linalg.norm(lab.T_camera_block[:3, 3])) for lab in labels]
    for i, lab in enumerate(labels):
        nearer = [o for j, o in enumerate(labels) if dist[j] < dist[i] - 1e-9]
        hidden = _hidden_by(lab, nearer)
        lab.visible *= 1.0 - hidden
        lab.glyph_visible *= 1.0 - hidden  # the glyph sits in the middle: as exposed
        lab.ignore = label_ignored(lab.box, lab.visible, lab.glyph_visible, rand)
    return labels
