"""Collecting calibration views live or in the simulator, as ROS's camera_calibration does.

A frame is kept only when the board is found, sharp, and seen from a pose unlike those
already kept. "Unlike" is ROS camera_calibration's measure: each view is summarised by four
numbers in [0, 1], ``(x, y, size, skew)``: where the board's centre is across the image
(allowing for its size), its size ``sqrt(area / image area)`` and its skew
``min(1, 2 |pi/2 - angle at the top-right corner|)``; a view is new when the L1 distance of
its parameters to every kept view's exceeds ``min_distance`` (0.2). Progress on each is the
range covered over a target range (0.7, 0.7, 0.4, 0.5).

:class:`ViewSelector` does the selection for any source of frames. :func:`plan_views` picks
arm configurations that show a board of known pose completely (the simulator's case), and
:func:`capture_with_arm` moves an arm through them, offering each frame to a selector and
recording the joint readings with each kept view (for hand-eye calibration).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from picker.calibration.boards import Board, BoardDetection, detect, edge_width_px
from picker.calibration.intrinsics import ViewRecord
from picker.camera import CameraModel
from picker.geometry import inv_T, transform_points

__all__ = ["KeptView", "ViewSelector", "capture_with_arm", "plan_views", "view_parameters"]

#: ROS camera_calibration's target ranges of (x, y, size, skew).
PARAM_RANGES = (0.7, 0.7, 0.4, 0.5)
PARAM_NAMES = ("X", "Y", "Size", "Skew")


def _outside_corners(board: Board, det: BoardDetection) -> np.ndarray:
    """Four outermost corners, up-left, up-right, down-right, down-left (4 x 2 px)."""
    nc = board.pattern_size[0]
    c, r = det.ids % nc, det.ids // nc
    picks = (np.argmin(c + r), np.argmax(c - r), np.argmax(c + r), np.argmax(r - c))
    return det.corners_px[list(picks)]


def view_parameters(board: Board, det: BoardDetection, size: tuple[int, int]) -> np.ndarray:
    """ROS camera_calibration's ``(x, y, size, skew)`` of one view, each in [0, 1]."""
    w, h = size
    ul, ur, dr, dl = _outside_corners(board, det)
    a, b = ur - ul, dl - ul
    p, q = ur - dr, dl - dr
    area = 0.5 * (abs(a[0] * b[1] - a[1] * b[0]) + abs(p[0] * q[1] - p[1] * q[0]))
    ab, cb = ul - ur, dr - ur
    cos = float(ab @ cb / max(np.linalg.norm(ab) * np.linalg.norm(cb), 1e-12))
    skew = min(1.0, 2.0 * abs(math.pi / 2 - math.acos(np.clip(cos, -1.0, 1.0))))
    border = math.sqrt(area)
    xs, ys = det.corners_px[:, 0], det.corners_px[:, 1]
    px = min(1.0, max(0.0, (float(xs.mean()) - border / 2) / max(w - border, 1.0)))
    py = min(1.0, max(0.0, (float(ys.mean()) - border / 2) / max(h - border, 1.0)))
    return np.array([px, py, math.sqrt(area / (w * h)), skew])


@dataclass
class KeptView:
    """A view the selector kept: its image, detection, parameters, and what came with it."""

    record: ViewRecord
    image: np.ndarray
    params: np.ndarray
    extra: dict = field(default_factory=dict)


@dataclass
class ViewSelector:
    """Keeps the frames worth calibrating from (see the module docstring).

    Args:
        board: the board to look for.
        wanted: views to collect.
        min_distance: L1 distance in (x, y, size, skew) a new view must keep from every kept one.
        max_edge_width_px: blurrier views are refused.
        min_corners: ChArUco views with fewer corners are refused.
        on_keep: called with each view as it is kept (e.g. to write it to disk at once, so
            an interrupted capture keeps what it had).
    """

    board: Board
    wanted: int = 20
    min_distance: float = 0.2
    max_edge_width_px: float = 4.0
    min_corners: int = 12
    on_keep: Callable[[KeptView], None] | None = None
    kept: list[KeptView] = field(default_factory=list)
    offered: int = 0

    def offer(self, image: np.ndarray, name: str, **extra: object) -> tuple[bool, str]:
        """Consider one frame. Returns ``(kept, why)``; ``extra`` is stored with a kept view."""
        self.offered += 1
        if self.done:
            return False, f"enough views ({len(self.kept)}/{self.wanted})"
        det = detect(self.board, image, min_corners=self.min_corners)
        if det is None:
            return False, "board not found"
        width = edge_width_px(image, det)
        if width > self.max_edge_width_px:
            return False, f"blurred (edge width {width:.1f} px)"
        size = (image.shape[1], image.shape[0])
        params = view_parameters(self.board, det, size)
        if self.kept:
            d = min(float(np.abs(params - k.params).sum()) for k in self.kept)
            if d <= self.min_distance:
                return False, f"too like a kept view (distance {d:.2f} <= {self.min_distance})"
        rec = ViewRecord(name, detection=det, edge_width_px=width)
        view = KeptView(rec, image.copy(), params, dict(extra))
        self.kept.append(view)
        if self.on_keep is not None:
            self.on_keep(view)
        return True, "kept"

    def progress(self) -> dict[str, float]:
        """Coverage of x, y, size and skew, each in [0, 1] (1: the target range is spanned)."""
        if not self.kept:
            return dict.fromkeys(PARAM_NAMES, 0.0)
        P = np.array([k.params for k in self.kept])
        span = P.max(axis=0) - P.min(axis=0)
        return {
            n: min(float(s) / r, 1.0)
            for n, s, r in zip(PARAM_NAMES, span, PARAM_RANGES, strict=True)
        }

    @property
    def done(self) -> bool:
        return len(self.kept) >= self.wanted

    def status_line(self) -> str:
        """``X [#######---] 0.71  Y [...]  Size [...]  Skew [...]  views 12/20``."""
        parts = []
        for n, v in self.progress().items():
            bars = int(round(v * 10))
            parts.append(f"{n} [{'#' * bars}{'-' * (10 - bars)}] {v:4.2f}")
        return "  ".join(parts) + f"  views {len(self.kept)}/{self.wanted}"


def plan_views(
    predict_corners: Callable[[np.ndarray], np.ndarray],
    q_center: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    camera: CameraModel,
    *,
    spread: Sequence[float] | np.ndarray | float = 0.3,
    n_candidates: int = 400,
    n_views: int = 30,
    margin_px: float = 12.0,
    min_visible: float = 1.0,
    seed: int = 0,
) -> list[np.ndarray]:
    """Arm configurations that show the whole board, chosen for varied views.

    Candidates are drawn uniformly within ``q_center +- spread`` (rad, per joint, inside the
    limits); those whose predicted corners (``min_visible`` of them) fall ``margin_px`` inside
    the image are
    ranked greedily by farthest-point sampling in ``(x, y, size, skew)``.

    Args:
        predict_corners: ``q -> N x 3`` board corners in the camera frame [m].
        q_center: a configuration that sees the board.
        lower, upper: joint limits [rad].
        camera: model used to predict the image (the nominal one is enough to aim).
        spread: half-width of the joint perturbations [rad].
        n_candidates: configurations drawn.
        n_views: configurations returned (fewer if fewer qualify).
        margin_px: corners must fall this far inside the image.
        min_visible: fraction of the corners that must (1: the whole board; a ChArUco board
            can be calibrated from partial views).
        seed: the random draw.
    """
    rng = np.random.default_rng(seed)
    spread_a = np.broadcast_to(np.asarray(spread, float), q_center.shape)
    qs, feats = [], []
    size = (camera.width, camera.height)
    for i in range(n_candidates):
        q = q_center if i == 0 else q_center + rng.uniform(-1, 1, q_center.shape) * spread_a
        q = np.clip(q, lower, upper)
        P = predict_corners(q)
        if np.any(P[:, 2] <= 0.05):
            continue
        uv = camera.project(P)
        inside = camera.in_image(uv, margin_px)
        if inside.mean() < min_visible or inside.sum() < 4:
            continue
        qs.append(q)
        feats.append(_grid_params(uv[inside], size))
    if not qs:
        return []
    F = np.array(feats)
    chosen = [0]
    dist = np.abs(F - F[0]).sum(axis=1)
    while len(chosen) < min(n_views, len(qs)):
        k = int(np.argmax(dist))
        chosen.append(k)
        dist = np.minimum(dist, np.abs(F - F[k]).sum(axis=1))
    return [qs[k] for k in chosen]


def _grid_params(uv: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """:func:`view_parameters` of a predicted complete view (outer corners by extremes)."""
    hull_ids = _extreme_ids(uv)
    w, h = size
    ul, ur, dr, dl = uv[hull_ids]
    a, b = ur - ul, dl - ul
    p, q = ur - dr, dl - dr
    area = 0.5 * (abs(a[0] * b[1] - a[1] * b[0]) + abs(p[0] * q[1] - p[1] * q[0]))
    ab, cb = ul - ur, dr - ur
    cos = float(ab @ cb / max(np.linalg.norm(ab) * np.linalg.norm(cb), 1e-12))
    skew = min(1.0, 2.0 * abs(math.pi / 2 - math.acos(np.clip(cos, -1.0, 1.0))))
    border = math.sqrt(area)
    px = min(1.0, max(0.0, (float(uv[:, 0].mean()) - border / 2) / max(w - border, 1.0)))
    py = min(1.0, max(0.0, (float(uv[:, 1].mean()) - border / 2) / max(h - border, 1.0)))
    return np.array([px, py, math.sqrt(area / (w * h)), skew])


def _extreme_ids(uv: np.ndarray) -> list[int]:
    s, d = uv[:, 0] + uv[:, 1], uv[:, 0] - uv[:, 1]
    return [int(np.argmin(s)), int(np.argmax(d)), int(np.argmax(s)), int(np.argmin(d))]


def capture_with_arm(
    selector: ViewSelector,
    configurations: Sequence[np.ndarray],
    move: Callable[[np.ndarray], np.ndarray],
    read_image: Callable[[], np.ndarray],
    *,
    progress: Callable[[int, bool, str], None] | None = None,
) -> list[KeptView]:
    """Visit configurations, offering each frame to the selector, until it has enough.

    Args:
        selector: decides which frames to keep.
        configurations: where to move the arm, in order.
        move: moves the arm there and returns the joint readings once it has settled
            (the encoders' values, kept with the view as ``extra["q"]``).
        read_image: a fresh frame from the camera.
        progress: called with (index, kept, why) after each configuration.

    Returns:
        The kept views.
    """
    for i, q in enumerate(configurations):
        if selector.done:
            break
        q_read = move(np.asarray(q, float))
        image = read_image()
        kept, why = selector.offer(image, f"view{i:03d}", q=np.asarray(q_read, float))
        if progress is not None:
            progress(i, kept, why)
    return selector.kept


def board_in_camera(
    T_world_base: np.ndarray,
    fk_camera: Callable[[np.ndarray], np.ndarray],
    corners_world: np.ndarray,
) -> Callable[[np.ndarray], np.ndarray]:
    """``q -> corners in the camera frame`` for :func:`plan_views` (``fk_camera`` gives
    ``T_base_camera(q)``)."""

    def predict(q: np.ndarray) -> np.ndarray:
        return transform_points(inv_T(T_world_base @ fk_camera(q)), corners_world)

    return predict
