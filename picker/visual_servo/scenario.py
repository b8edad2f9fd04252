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
from numpy.typing import NDArray

from picker.camera import CameraModel
from picker.errors import ConfigError
from picker.geometry import inv_T, make_T, transform_points
from picker.tomlfile import read_toml
from picker.visual_servo.gains import AdaptiveGain, ConstantGain, Gain
from picker.visual_servo.interaction import INTERACTION_CHOICES

F64 = NDArray[np.float64]

__all__ = ["DEPTH_SOURCES", "Scenario", "load_scenario"]

#: Values of ``[law] depth``: the depths used with the current features.
DEPTH_SOURCES: tuple[str, ...] = ("true", "desired", "fixed")

_KEYS: dict[str, set[str]] = {
    "camera": {"K", "image_size", "dist"},
    "scene": {"points"},
    "start": {"T_world_camera"},
    "desired": {"pixels", "T_world_camera", "Z"},
    "law": {"interaction", "depth", "Z", "gain"},
    "sim": {"dt", "max_steps", "max_linear", "max_angular"},
    "stop": {"error_norm"},
}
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


class _Reader:
    """Typed access to a parsed TOML document; every failure names the file and the key."""

    def __init__(self, path: Path, doc: dict[str, Any]) -> None:
        self.path = path
        self.doc = doc

    def fail(self, key: str, problem: str) -> ConfigError:
        return ConfigError(self.path, problem, key=key)

    def table(self, name: str) -> dict[str, Any]:
        t = self.doc.get(name)
        if t is None:
            raise self.fail(name, f"missing [{name}] table")
        if not isinstance(t, dict):
            raise self.fail(name, f"expected a table [{name}], got {type(t).__name__}")
        unknown = sorted(set(t) - _KEYS[name])
        if unknown:
            raise self.fail(
                f"{name}.{unknown[0]}", f"unknown key (expected one of {sorted(_KEYS[name])})"
            )
        return t

    def number(self, t: dict, where: str, key: str, *, positive: bool = True) -> float:
        if key not in t:
            raise self.fail(f"{where}.{key}", "missing")
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(f"{where}.{key}", f"expected a finite number, got {v!r}")
        if positive and not v > 0:
            raise self.fail(f"{where}.{key}", f"must be positive, got {v!r}")
        return float(v)

    def matrix(self, t: dict, where: str, key: str, shape: tuple[int | None, int]) -> F64:
        """A nested list of numbers with the given shape (None: any number of rows >= 1)."""
        name = f"{where}.{key}"
        if key not in t:
            raise self.fail(name, "missing")
        v = t[key]
        rows, cols = shape
        want = f"{rows if rows is not None else 'N'} x {cols}"
        ok = (
            isinstance(v, list)
            and len(v) >= 1
            and all(isinstance(r, list) and len(r) == cols for r in v)
            and all(isinstance(x, int | float) and not isinstance(x, bool) for r in v for x in r)
        )
        if not ok or (rows is not None and len(v) != rows):
            raise self.fail(name, f"expected a {want} array of numbers, got {_brief(v)}")
        a = np.array(v, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise self.fail(name, "contains non-finite values")
        return a

    def pose(self, t: dict, where: str, key: str = "T_world_camera") -> F64:
        T = self.matrix(t, where, key, (4, 4))
        name = f"{where}.{key}"
        if not np.allclose(T[3], [0, 0, 0, 1], atol=0, rtol=0):
            raise self.fail(name, f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > _ROTATION_TOL or np.linalg.det(R) <= 0:
            raise self.fail(
                name,
                f"upper-left 3x3 is not a rotation (orthonormal within {_ROTATION_TOL:g}, det +1)",
            )
        # Files carry rounded decimals: project onto SO(3) so the simulation stays rigid.
        U, _, Vt = np.linalg.svd(R)
        return make_T(U @ Vt, T[:3, 3])


def _brief(v: object) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Raises:
        ConfigError: naming the file, the key and the problem.
    """
    path = Path(path)
    doc = read_toml(path, "scenario file")
    r = _Reader(path, doc)
    unknown = sorted(set(doc) - set(_KEYS))
    if unknown:
        raise r.fail(unknown[0], f"unknown table (expected {sorted(_KEYS)})")

    camera = _camera(r)
    pts = r.matrix(r.table("scene"), "scene", "points", (None, 3))
    n = pts.shape[0]

    T_start = r.pose(r.table("start"), "start")
    _check_visible(r, camera, pts, T_start, "start.T_world_camera")

    desired = r.table("desired")
    has_px, has_T = "pixels" in desired, "T_world_camera" in desired
    if has_px == has_T:
        raise r.fail("desired", "give exactly one of pixels (N x 2) or T_world_camera (4x4)")
    Z_star: F64 | None = None
    T_desired: F64 | None = None
    if has_T:
        T_desired = r.pose(desired, "desired")
        P_c = _check_visible(r, camera, pts, T_desired, "desired.T_world_camera")
        desired_px = camera.project(P_c)
        Z_star = P_c[:, 2].copy()
        if "Z" in desired:
            raise r.fail("desired.Z", "not allowed with desired.T_world_camera (it gives Z*)")
    else:
        desired_px = r.matrix(desired, "desired", "pixels", (n, 2))
        if not np.all(np.isfinite(camera.normalize(desired_px))):
            raise r.fail("desired.pixels", "some pixels have no preimage in the camera model")
        if "Z" in desired:
            Z_star = _depths(r, desired, "desired", n)

    law = r.table("law")
    interaction = _choice(r, law, "law", "interaction", INTERACTION_CHOICES, "current")
    depth = _choice(r, law, "law", "depth", DEPTH_SOURCES, "true")
    Z_fixed = r.number(law, "law", "Z") if depth == "fixed" else None
    if depth != "fixed" and "Z" in law:
        raise r.fail("law.Z", 'only used with depth = "fixed"')
    needs_star = interaction != "current" or depth == "desired"
    if needs_star and Z_star is None:
        if Z_fixed is None:
            raise r.fail(
                "desired.Z",
                f"missing: interaction {interaction!r} / depth {depth!r} need the desired "
                "depths Z*; give desired.Z (a number or one per point) or a desired pose",
            )
        Z_star = np.full(n, Z_fixed)
    gain = _gain(r, law)

    sim = r.table("sim")
    dt = r.number(sim, "sim", "dt")
    steps = sim.get("max_steps")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
        raise r.fail("sim.max_steps", f"expected a positive integer, got {steps!r}")
    max_lin = r.number(sim, "sim", "max_linear") if "max_linear" in sim else math.inf
    max_ang = r.number(sim, "sim", "max_angular") if "max_angular" in sim else math.inf
    stop = r.number(r.table("stop"), "stop", "error_norm")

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
        dt=dt,
        max_steps=steps,
        max_linear=max_lin,
        max_angular=max_ang,
        stop_error_norm=stop,
    )


def _camera(r: _Reader) -> CameraModel:
    t = r.table("camera")
    K = r.matrix(t, "camera", "K", (3, 3))
    size = t.get("image_size")
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)
    ):
        raise r.fail("camera.image_size", f"expected [width, height] in pixels, got {size!r}")
    dist = np.zeros(5)
    if "dist" in t:
        d = t["dist"]
        if not (
            isinstance(d, list)
            and len(d) in (4, 5)
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in d)
        ):
            raise r.fail("camera.dist", f"expected [k1, k2, p1, p2(, k3)], got {_brief(d)}")
        dist[: len(d)] = d
    try:
        return CameraModel(K, dist, size[0], size[1])
    except ValueError as e:
        key = "camera.dist" if str(e).startswith("distortion") else "camera.K"
        raise r.fail(key, str(e)) from None


def _check_visible(r: _Reader, camera: CameraModel, pts: F64, T_world_camera: F64, key: str) -> F64:
    """Scene points in the camera frame; each must be in front and inside the lens model."""
    P_c = transform_points(inv_T(T_world_camera), pts)
    behind = np.flatnonzero(~(P_c[:, 2] > 0))
    if behind.size:
        raise r.fail(key, f"scene points {behind.tolist()} are behind the camera")
    bad = np.flatnonzero(~np.all(np.isfinite(camera.project(P_c)), axis=1))
    if bad.size:
        raise r.fail(key, f"scene points {bad.tolist()} are outside the camera model's domain")
    return P_c


def _depths(r: _Reader, t: dict, where: str, n: int) -> F64:
    v = t["Z"]
    if isinstance(v, list):
        if len(v) != n or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and x > 0 for x in v
        ):
            raise r.fail(f"{where}.Z", f"expected {n} positive depths, got {_brief(v)}")
        return np.array(v, dtype=np.float64)
    return np.full(n, r.number(t, where, "Z"))


def _choice(
    r: _Reader, t: dict, where: str, key: str, choices: tuple[str, ...], default: str
) -> str:
    v = t.get(key, default)
    if v not in choices:
        raise r.fail(f"{where}.{key}", f"expected one of {list(choices)}, got {v!r}")
    return str(v)


def _gain(r: _Reader, law: dict) -> Gain:
    if "gain" not in law:
        raise r.fail("law.gain", "missing")
    g = law["gain"]
    if isinstance(g, dict):
        extra = sorted(set(g) - {"lambda0", "lambda_inf", "slope0"})
        if extra:
            raise r.fail(
                f"law.gain.{extra[0]}", "unknown key (expected lambda0, lambda_inf, slope0)"
            )
        lam0 = r.number(g, "law.gain", "lambda0")
        lam_inf = r.number(g, "law.gain", "lambda_inf")
        slope = r.number(g, "law.gain", "slope0", positive=False)
        if slope < 0:
            raise r.fail("law.gain.slope0", f"must be >= 0 (ViSP's positive slope), got {slope}")
        return AdaptiveGain(lam0, lam_inf, slope)
    return ConstantGain(r.number(law, "law", "gain"))
