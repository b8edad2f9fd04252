"""Scenario files for the free-flying camera simulator (``picker servo sim --scenario``).

A scenario is a TOML file; the format is documented in ``docs/servo_scenarios.md``.
:func:`load_scenario` validates it into a :class:`Scenario`; every problem is a
:class:`~picker.errors.ConfigError` naming the file and the key (e.g. ``law.gain.slope0``).
Unknown keys are errors too, so a typo cannot silently fall back to a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from picker.arrays import F64
from picker.camera import CameraModel
from picker.config import (
    Int,
    Matrix,
    Num,
    OneOf,
    Pair,
    Seq,
    Str,
    TableSchema,
    config_error,
    load_toml,
)
from picker.geometry import inv_T, make_T, transform_points
from picker.visual_servo.gains import AdaptiveGain, ConstantGain, Gain
from picker.visual_servo.interaction import INTERACTION_CHOICES
from picker.visual_servo.law_registry import LAW_NAMES
from picker.visual_servo.target_motion import TargetMotion

__all__ = ["DEPTH_SOURCES", "SCENARIO_SCHEMA", "Scenario", "load_scenario", "square_side"]

#: Values of ``[law] depth``: the depths used with the current features.
DEPTH_SOURCES: tuple[str, ...] = ("true", "desired", "fixed")

_ROTATION_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario (shapes as in the file; SI units, pixels where K is in pixels).

    Attributes:
        path: the file it came from.
        camera: intrinsics, distortion and image size.
        points_world: N x 3 scene points, world frame [m].
        T_world_camera_start: 4x4 start pose of the camera.
        desired_px: N x 2 desired (distorted) pixels s* (projected when the file gives a pose).
        T_world_camera_desired: 4x4 desired pose, or None when the file gives pixels.
        Z_desired: (N,) desired depths Z* [m], or None when neither the file nor the desired
            pose gives them (only allowed when the law does not need them).
        interaction: ``current``, ``desired``, ``mean`` or ``mean_pinv``.
        depth: ``true``, ``desired`` or ``fixed``: depths used with the current features.
        Z_fixed: the constant depth [m] for ``depth = "fixed"``, else None.
        gain: lambda [1/s], constant or adaptive.
        dt: control period [s].
        max_steps: the run stops unconverged after this many control steps.
        max_linear: linear speed limit per component [m/s] (inf: none).
        max_angular: angular speed limit per component [rad/s] (inf: none).
        stop_error_norm: converged when ``||s - s*|| <=`` this, in the units of K.
        law: the control law's name (:data:`~picker.visual_servo.law_registry.LAW_NAMES`).
        ki: the integral law's mu [1/s^2].
        integral_on_px: the integral law switches on under this RMS error [px].
        kalman_accel: the Kalman law's feature-acceleration density [(1/s^2)^2 s].
        kalman_meas_px: the Kalman law's measurement sigma [px].
        broyden_alpha: the Broyden law's update gain.
        broyden_probe: its probing speed (m/s and rad/s); 0: start from the model.
        target: how the scene points move (a still target by default).
    """

    path: Path
    camera: CameraModel
    points_world: F64
    T_world_camera_start: F64
    desired_px: F64
    T_world_camera_desired: F64 | None
    Z_desired: F64 | None
    interaction: str
    depth: str
    Z_fixed: float | None
    gain: Gain
    dt: float
    max_steps: int
    max_linear: float
    max_angular: float
    stop_error_norm: float
    law: str = "ibvs"
    ki: float = 1.5
    integral_on_px: float = 0.0
    kalman_accel: float = 0.01
    kalman_meas_px: float = 1.0
    broyden_alpha: float = 0.5
    broyden_probe: float = 0.0
    target: TargetMotion = TargetMotion()


_POS = Num(gt=0)


def _positive(default: float) -> Num:
    return Num(gt=0, default=default)


#: The scenario file's declaration (see ``docs/servo_scenarios.md``).
SCENARIO_SCHEMA = TableSchema(
    {
        "camera": TableSchema(
            {
                "K": Matrix(3, 3),
                "image_size": Pair(Int(gt=0), ordered=False, names=("width", "height")),
                # |k| <= 1e4: far past any lens, and where the fold radius still computes.
                "dist": Seq(
                    Num(ge=-1e4, le=1e4),
                    min_len=4,
                    max_len=5,
                    what="[k1, k2, p1, p2(, k3)]",
                    default=(),
                ),
            }
        ),
        "scene": TableSchema({"points": Matrix(None, 3)}),
        "start": TableSchema({"T_world_camera": Matrix(4, 4)}),
        "desired": TableSchema(
            {
                "pixels": Matrix(None, 2, default=None),
                "T_world_camera": Matrix(4, 4, default=None),
                "Z": OneOf(_POS, Seq(_POS, min_len=1), default=None),
            }
        ),
        "law": TableSchema(
            {
                "name": Str(choices=LAW_NAMES, default=LAW_NAMES[0]),
                "ki": Num(ge=0, default=1.5),
                "integral_on_px": Num(ge=0, default=0.0),
                "kalman_accel": _positive(0.01),
                "kalman_meas_px": _positive(1.0),
                "broyden_alpha": Num(gt=0, le=1, default=0.5),
                "broyden_probe": Num(ge=0, default=0.0),
                "interaction": Str(choices=tuple(INTERACTION_CHOICES), default="current"),
                "depth": Str(choices=DEPTH_SOURCES, default="true"),
                "Z": Num(gt=0, default=None),
                "gain": OneOf(
                    _POS,
                    TableSchema({"lambda0": _POS, "lambda_inf": _POS, "slope0": Num(ge=0)}),
                ),
            }
        ),
        "sim": TableSchema(
            {
                "dt": _POS,
                "max_steps": Int(gt=0),
                "max_linear": Num(gt=0, default=math.inf),
                "max_angular": Num(gt=0, default=math.inf),
            }
        ),
        "stop": TableSchema({"error_norm": _POS}),
        "target": TableSchema(
            {
                "velocity": Seq(
                    Num(), min_len=3, max_len=3, what="[ux, uy, uz]", default=(0.0,) * 3
                ),
                "rate": Num(default=0.0),
                "centre": Seq(Num(), min_len=2, max_len=2, what="[cx, cy]", default=(0.0, 0.0)),
            },
            default={},
        ),
    }
)


def _pose(path: Path, key: str, rows: tuple[tuple[float, ...], ...]) -> F64:
    """A rigid 4x4 pose from its rows; the rotation is re-orthonormalised."""
    T = np.array(rows)
    if not np.array_equal(T[3], [0, 0, 0, 1]):
        raise config_error(path, key, f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > _ROTATION_TOL or np.linalg.det(R) <= 0:
        raise config_error(
            path,
            key,
            f"upper-left 3x3 is not a rotation (orthonormal within {_ROTATION_TOL:g}, det +1)",
        )
    # Files carry rounded decimals: project onto SO(3) so the simulation stays rigid.
    U, _, Vt = np.linalg.svd(R)
    return make_T(U @ Vt, T[:3, 3])


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Raises:
        ConfigError: naming the file, the key and the problem.
    """
    path = Path(path)
    doc = load_toml(path, SCENARIO_SCHEMA, "scenario file")
    camera = _camera(path, doc["camera"])
    pts = np.array(doc["scene"]["points"])
    n = pts.shape[0]

    T_start = _pose(path, "start.T_world_camera", doc["start"]["T_world_camera"])
    _check_visible(path, camera, pts, T_start, "start.T_world_camera")

    desired_px, T_desired, Z_star = _desired(path, doc["desired"], camera, pts)
    law = doc["law"]
    interaction, depth, Z_fixed = law["interaction"], law["depth"], law["Z"]
    Z_star = _law_depths(path, interaction, depth, Z_fixed, Z_star, n)
    g = law["gain"]
    gain: Gain = (
        AdaptiveGain(g["lambda0"], g["lambda_inf"], g["slope0"])
        if isinstance(g, dict)
        else ConstantGain(g)
    )
    if law["name"] == "pbvs" and square_side(pts) is None:
        raise config_error(
            path, "law.name", "'pbvs' needs a scene of 4 points forming a square (its pose "
            "is estimated from them, in the order they go round it)"
        )  # fmt: skip
    sim = doc["sim"]
    tg = doc["target"]
    return Scenario(
        path=path,
        camera=camera,
        points_world=pts,
        T_world_camera_start=T_start,
        desired_px=desired_px,
        T_world_camera_desired=T_desired,
        Z_desired=Z_star,
        interaction=interaction,
        depth=depth,
        Z_fixed=Z_fixed,
        gain=gain,
        dt=sim["dt"],
        max_steps=sim["max_steps"],
        max_linear=sim["max_linear"],
        max_angular=sim["max_angular"],
        stop_error_norm=doc["stop"]["error_norm"],
        law=law["name"],
        ki=law["ki"],
        integral_on_px=law["integral_on_px"],
        kalman_accel=law["kalman_accel"],
        kalman_meas_px=law["kalman_meas_px"],
        broyden_alpha=law["broyden_alpha"],
        broyden_probe=law["broyden_probe"],
        target=TargetMotion(tuple(tg["velocity"]), tg["rate"], tuple(tg["centre"])),
    )


def _desired(
    path: Path, desired: dict[str, Any], camera: CameraModel, pts: F64
) -> tuple[F64, F64 | None, F64 | None]:
    """The ``[desired]`` table: (s* pixels, the desired pose or None, Z* or None)."""
    n = pts.shape[0]
    has_px, has_T = desired["pixels"] is not None, desired["T_world_camera"] is not None
    if has_px == has_T:
        raise config_error(
            path, "desired", "give exactly one of pixels (N x 2) or T_world_camera (4x4)"
        )
    Z_star: F64 | None = None
    if has_T:
        T_desired = _pose(path, "desired.T_world_camera", desired["T_world_camera"])
        P_c = _check_visible(path, camera, pts, T_desired, "desired.T_world_camera")
        if desired["Z"] is not None:
            raise config_error(
                path, "desired.Z", "not allowed with desired.T_world_camera (it gives Z*)"
            )
        return camera.project(P_c), T_desired, P_c[:, 2].copy()
    desired_px = np.array(desired["pixels"])
    if desired_px.shape[0] != n:
        raise config_error(
            path,
            "desired.pixels",
            f"expected {n} pixels (one per scene point), got {desired_px.shape[0]}",
        )
    if not np.all(np.isfinite(camera.normalize(desired_px))):
        raise config_error(
            path, "desired.pixels", "some pixels have no preimage in the camera model"
        )
    if desired["Z"] is not None:
        Z_star = _depths(path, desired["Z"], n)
    return desired_px, None, Z_star


def square_side(points: F64) -> float | None:
    """The side [m] of the square the 4 scene points go round in order, or None when they do
    not form one (within 1e-6 m): PBVS estimates the square's pose from its side."""
    if points.shape[0] != 4:
        return None
    sides = np.linalg.norm(points - np.roll(points, -1, axis=0), axis=1)
    diagonals = np.linalg.norm(points[:2] - points[2:], axis=1)
    side = float(sides.mean())
    square = np.allclose(sides, side, atol=1e-6) and np.allclose(
        diagonals, side * 2**0.5, atol=1e-6
    )
    return side if square and side > 0 else None


def _law_depths(
    path: Path, interaction: str, depth: str, Z_fixed: float | None, Z_star: F64 | None, n: int
) -> F64 | None:
    """Check the ``[law]`` depth settings; Z* (filled from ``law.Z`` where the law needs it)."""
    if depth == "fixed" and Z_fixed is None:
        raise config_error(path, "law.Z", 'missing (depth = "fixed" needs it)')
    if depth != "fixed" and Z_fixed is not None:
        raise config_error(path, "law.Z", 'only used with depth = "fixed"')
    needs_star = interaction != "current" or depth == "desired"
    if needs_star and Z_star is None:
        if Z_fixed is None:
            raise config_error(
                path,
                "desired.Z",
                f"missing: interaction {interaction!r} / depth {depth!r} need the desired "
                "depths Z*; give desired.Z (a number or one per point) or a desired pose",
            )
        Z_star = np.full(n, Z_fixed)
    return Z_star


def _camera(path: Path, t: dict[str, Any]) -> CameraModel:
    dist = np.zeros(5)
    dist[: len(t["dist"])] = t["dist"]
    width, height = t["image_size"]
    try:
        return CameraModel(np.array(t["K"]), dist, width, height)
    except ValueError as e:
        key = "camera.dist" if str(e).startswith("distortion") else "camera.K"
        raise config_error(path, key, str(e)) from None


def _check_visible(path: Path, camera: CameraModel, pts: F64, T_world_camera: F64, key: str) -> F64:
    """Scene points in the camera frame; each must be in front and inside the lens model."""
    P_c = transform_points(inv_T(T_world_camera), pts)
    behind = np.flatnonzero(~(P_c[:, 2] > 0))
    if behind.size:
        raise config_error(path, key, f"scene points {behind.tolist()} are behind the camera")
    bad = np.flatnonzero(~np.all(np.isfinite(camera.project(P_c)), axis=1))
    if bad.size:
        raise config_error(
            path, key, f"scene points {bad.tolist()} are outside the camera model's domain"
        )
    return P_c


def _depths(path: Path, Z: float | tuple[float, ...], n: int) -> F64:
    if isinstance(Z, tuple):
        if len(Z) != n:
            raise config_error(path, "desired.Z", f"expected {n} positive depths, got {list(Z)}")
        return np.array(Z, dtype=np.float64)
    return np.full(n, Z)
