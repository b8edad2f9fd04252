"""Survey poses: the fixed waist turns of the default table, or views that cover a region.

A crowded table spreads blocks over the arm's whole reachable area, which the three waist
turns of the survey pose do not see. A scene that asks for it (``[survey] cover = true``)
gets views generated from its block region, an annulus sector (distances ``r`` from the
base, bearings ``b``): rings of camera positions looking straight down from ``height``, the
image's short side radial. A view sees ``d (W / fx)`` across and ``d (H / fy)`` radially,
``d`` the camera's distance to the blocks' top faces; neighbouring views share ``overlap``
of that, so a block cut by one view's border is whole in the next (``overlap`` at least a
block side over the footprint). Rings are visited alternately left-right and right-left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from picker.camera import CameraModel
from picker.errors import UnreachableError
from picker.kinematics import ArmModel
from picker.poses import camera_down, reach_camera_pose


@dataclass(frozen=True)
class SurveyCover:
    """The region that survey views must cover, and how they look at it.

    Attributes:
        r: (min, max) distance of block centres from the base [m].
        bearing: (min, max) bearing of block centres [rad], 0 straight ahead.
        height: camera above the table [m].
        overlap: share of a view's footprint that its neighbours see too.
    """

    r: tuple[float, float]
    bearing: tuple[float, float]
    height: float = 0.25
    overlap: float = 0.3


def _spread(lo: float, hi: float, width: float, step: float) -> np.ndarray:
    """Centres of windows of ``width`` that cover [lo, hi], at most ``step`` apart."""
    span = hi - lo
    if span <= width:
        return np.array([(lo + hi) / 2])
    n = math.ceil((span - width) / step) + 1
    return np.linspace(lo + width / 2, hi - width / 2, n)


def cover_eyes(
    cover: SurveyCover, camera: CameraModel, side: float
) -> list[tuple[float, float, float]]:
    """Camera positions (x, y) [m] and yaws [rad] of views that cover the region (see the
    module docstring), rings from the base outwards."""
    d = cover.height - side  # to the blocks' top faces
    along, across = d * camera.height / camera.fy, d * camera.width / camera.fx
    keep = 1.0 - cover.overlap
    margin = side  # a block's centre at the edge of the region is whole in some view
    rings = _spread(cover.r[0] - margin, cover.r[1] + margin, along, keep * along)
    eyes = []
    for k, r in enumerate(rings):
        outer = r + along / 2
        width, step = across / outer, keep * across / outer  # angles at the ring's outer edge
        m = margin / max(r, 1e-3)
        b = _spread(cover.bearing[0] - m, cover.bearing[1] + m, width, step)
        for yaw in b if k % 2 == 0 else b[::-1]:
            eyes.append((float(r * math.cos(yaw)), float(r * math.sin(yaw)), float(yaw)))
    return eyes


def cover_poses(
    model: ArmModel,
    camera: CameraModel,
    cover: SurveyCover,
    side: float,
    q0: np.ndarray,
) -> list[np.ndarray]:
    """Joint angles of the covering views. A view out of reach is pulled towards the base
    (2 cm at a time, at most 4 times) and kept where the arm reaches it."""
    poses = []
    q = q0
    for x, y, yaw in cover_eyes(cover, camera, side):
        for pull in range(5):
            f = max(0.0, 1.0 - 0.02 * pull / max(math.hypot(x, y), 1e-3))
            try:
                q = reach_camera_pose(
                    model, camera_down(x * f, y * f, cover.height, yaw), q0=q, best_effort=True
                )
            except UnreachableError:
                continue
            q = np.clip(q, model.lower, model.upper)
            poses.append(q)
            break
    return poses


def survey_poses(
    model: ArmModel,
    camera: CameraModel,
    q_home: np.ndarray,
    yaws: tuple[float, ...],
    cover: SurveyCover | None,
    side: float,
) -> list[np.ndarray]:
    """The task's survey poses: the covering views when the table asks for them, else the
    home pose turned at the waist by each of ``yaws`` [rad]."""
    if cover is not None:
        poses = cover_poses(model, camera, cover, side, q_home)
        if poses:
            return poses
    out = []
    for dy in yaws:
        q = np.array(q_home, float)
        q[0] += dy
        out.append(np.clip(q, model.lower, model.upper))
    return out


def cover_from_scene(scene: object) -> SurveyCover | None:
    """The region to cover, from a scene whose ``[survey]`` asks for it (else None): its
    polar limits, or those of its block region's box."""
    spec = scene.survey  # type: ignore[attr-defined]
    if not spec.cover:
        return None
    (x0, x1), (y0, y1) = scene.region_x, scene.region_y  # type: ignore[attr-defined]
    corners = [(x, y) for x in (x0, x1) for y in (y0, y1)]
    r = scene.region_r or (  # type: ignore[attr-defined]
        max(0.0, x0) if y0 <= 0 <= y1 else min(math.hypot(*c) for c in corners),
        max(math.hypot(*c) for c in corners),
    )
    bearing = scene.region_bearing or (  # type: ignore[attr-defined]
        min(math.atan2(c[1], c[0]) for c in corners),
        max(math.atan2(c[1], c[0]) for c in corners),
    )
    return SurveyCover(tuple(r), tuple(bearing), spec.height, spec.overlap)


def survey_again(left: int, placed_since: int, placed: int, count: int | None) -> bool:
    """Whether to survey the table once more after the planned blocks ran out.

    Yes while surveys are ``left`` (the scene's ``[survey] again`` less those done), blocks
    were placed since the last survey, and the request is not met (``--count``): on a
    crowded table the detector misses some blocks that touch their neighbours, and a block
    missed so shows once they are gone.

    Example:
        >>> survey_again(left=2, placed_since=5, placed=5, count=None)
        True
        >>> survey_again(left=2, placed_since=0, placed=5, count=None)  # nothing changed
        False
        >>> survey_again(left=1, placed_since=1, placed=3, count=3)  # request met
        False
    """
    return left > 0 and placed_since > 0 and (count is None or placed < count)
