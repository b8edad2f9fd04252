"""Pinhole camera with OpenCV's 5-coefficient ("plumb_bob") lens distortion.

Conventions:
    * Camera frame is optical: z forward, x right, y down (metres).
    * Normalized coordinates ``(x, y) = (X/Z, Y/Z)`` are *undistorted*; pixels are *distorted*.
    * Pixel centres sit at integer coordinates (OpenCV), so the image covers
      ``[-0.5, width - 0.5) x [-0.5, height - 0.5)``.
    * Points are rows: ``N x 3`` camera points, ``N x 2`` normalized or pixel points. Any leading
      shape works (``... x 3 -> ... x 2``).

Distortion (OpenCV order ``k1, k2, p1, p2, k3``), with ``r^2 = x^2 + y^2``::

    x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
    y' = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y
    u = fx x' + skew y' + cx,   v = fy y' + cy

The polynomial stops being one-to-one where it folds (radially where d r_d / d r = 0, for the
sim camera's k2 = -1.2111 at r = 0.678, pulled slightly inwards by the tangential terms).
Beyond the fold points map back *inwards*, so :meth:`CameraModel.project` returns nan for them
instead of a ghost pixel; and pixels beyond the fold's image (the extreme corners of the sim
camera, about 0.3 % of the frame) have no preimage, so :meth:`CameraModel.normalize` returns
nan for them.

Files: :func:`load_camera` reads OpenCV ``cv2.FileStorage`` YAML and ROS ``camera_info`` YAML;
:func:`save_opencv_yaml` and :func:`save_ros_yaml` write them.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from picker.errors import ConfigError
from picker.fileio import atomic_write_text

__all__ = [
    "CameraModel",
    "load_camera",
    "save_opencv_yaml",
    "save_ros_yaml",
    "sim_camera",
]

_NEWTON_ITERS = 30
# Accept a Newton solution only if it reproduces the pixel this closely (normalized units,
# i.e. ~1e-7 px): far below the 1e-6 the servo loop needs, far above float64 noise.
_NORMALIZE_TOL = 1e-10


def _check_model(
    K: np.ndarray, dist: np.ndarray, width: int, height: int
) -> tuple[str, str] | None:
    """First problem with a camera's parameters as ``(key, problem)``, or None if it is sound.

    Keys are the file keys, so :func:`load_camera` can name them.
    """
    for key, value in (("image_width", width), ("image_height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            return key, f"must be an integer number of pixels, got {value!r}"
        if value <= 0:
            return key, f"must be positive, got {value}"
    if K.shape != (3, 3):
        return "camera_matrix", f"must be 3x3, got shape {_shape_str(K.shape)}"
    if not np.all(np.isfinite(K)):
        return "camera_matrix", "contains non-finite values (nan or inf)"
    if dist.shape != (5,):
        return "distortion_coefficients", f"must have 5 values, got {dist.size}"
    if not np.all(np.isfinite(dist)):
        return "distortion_coefficients", "contains non-finite values (nan or inf)"
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        return "camera_matrix", f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}"
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        return "camera_matrix", "must be upper triangular with last row [0, 0, 1]"
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx <= width and 0 <= cy <= height):
        return (
            "camera_matrix",
            f"principal point ({cx:g}, {cy:g}) is outside the {width}x{height} image "
            "(inconsistent with image size)",
        )
    return None


def _shape_str(shape: tuple[int, ...]) -> str:
    return "x".join(str(s) for s in shape) if shape else "scalar"


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics, distortion and image size of one camera.

    Args:
        K: 3x3 intrinsics ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
        dist: (5,) distortion ``k1, k2, p1, p2, k3`` (OpenCV order, unitless).
        width: image width in pixels.
        height: image height in pixels.

    Raises:
        ValueError: wrong shapes, non-finite values, non-positive focal lengths or a principal
            point outside the image.

    Example:
        >>> cam = CameraModel(np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
        ...                   np.zeros(5), 640, 480)
        >>> cam.project(np.array([[0.1, 0.0, 1.0]]))
        array([[380., 240.]])
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64)
        dist = np.array(self.dist, dtype=np.float64).reshape(-1)
        problem = _check_model(K, dist, self.width, self.height)
        if problem is not None:
            raise ValueError(f"{problem[0]}: {problem[1]}")
        # Frozen means frozen: callers must not be able to change a shared model's arrays.
        K.flags.writeable = False
        dist.flags.writeable = False
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraModel):
            return NotImplemented
        return (
            self.width == other.width
            and self.height == other.height
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.dist, other.dist)
        )

    __hash__ = None  # type: ignore[assignment]  # holds arrays

    def __repr__(self) -> str:
        k1, k2, p1, p2, k3 = self.dist
        return (
            f"CameraModel({self.width}x{self.height}, fx={self.fx:g}, fy={self.fy:g}, "
            f"cx={self.cx:g}, cy={self.cy:g}, skew={self.skew:g}, "
            f"k1={k1:g}, k2={k2:g}, p1={p1:g}, p2={p2:g}, k3={k3:g})"
        )

    @property
    def fx(self) -> float:
        """Horizontal focal length [px]."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Vertical focal length [px]."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point, horizontal [px]."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point, vertical [px]."""
        return float(self.K[1, 2])

    @property
    def skew(self) -> float:
        """Axis skew ``K[0, 1]`` [px] (note: ``cv2.projectPoints`` ignores it)."""
        return float(self.K[0, 1])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.width, self.height

    @cached_property
    def fold_radius(self) -> float:
        """Normalized radius where the radial distortion stops increasing (``inf`` if never).

        Points of the normalized plane beyond it are not imaged by the model.
        """
        k1, k2, _, _, k3 = self.dist
        # d/dr [r (1 + k1 r^2 + k2 r^4 + k3 r^6)] = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3, s = r^2
        coeffs = np.array([7 * k3, 5 * k2, 3 * k1, 1.0])
        # Negligible terms (denormals) would send np.roots to inf; they fold nothing anyway.
        coeffs[np.abs(coeffs) < 1e-12] = 0.0
        coeffs = np.trim_zeros(coeffs, "f")
        roots = np.roots(coeffs) if coeffs.size > 1 else np.array([])
        s = [r.real for r in roots if abs(r.imag) <= 1e-12 * max(1.0, abs(r)) and r.real > 0]
        return math.sqrt(min(s)) if s else math.inf

    def distort(self, xy_n: np.ndarray) -> np.ndarray:
        """Apply distortion and intrinsics to normalized coordinates.

        This is the raw polynomial, as ``cv2.projectPoints`` computes it, also beyond the
        fold (unlike :meth:`project`).

        Args:
            xy_n: ``N x 2`` normalized undistorted coordinates.

        Returns:
            ``N x 2`` distorted pixel coordinates.
        """
        xy = _as_points(xy_n, 2, "xy_n")
        xd, yd = self._distort_normalized(xy[..., 0], xy[..., 1])
        return self._to_pixels(xd, yd)

    def project(self, P_c: np.ndarray) -> np.ndarray:
        """Project camera-frame points to distorted pixels.

        Args:
            P_c: ``N x 3`` points in the camera (optical) frame [m].

        Returns:
            ``N x 2`` pixels; rows are nan for points with ``Z <= 0`` and for points beyond
            the distortion's fold (which the polynomial would fold back into the image).

        Example:
            >>> sim_camera().project(np.array([[0.0, 0.0, 0.5]]))  # on the axis: principal point
            array([[322.1226, 222.6395]])
        """
        P = _as_points(P_c, 3, "P_c")
        Z = P[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = P[..., 0] / Z
            y = P[..., 1] / Z
        bad = ~(Z > 0) | ~self._in_domain(x, y)
        x = np.where(bad, np.nan, x)
        y = np.where(bad, np.nan, y)
        xd, yd = self._distort_normalized(x, y)
        return self._to_pixels(xd, yd)

    def normalize(self, uv_px: np.ndarray) -> np.ndarray:
        """Map distorted pixels to normalized undistorted coordinates (inverse of :meth:`distort`).

        Newton's method on the distortion polynomial with its analytic Jacobian, vectorised;
        the result reproduces the pixel to ~1e-7 px. Unlike ``cv2.undistortPoints`` (a fixed
        5-step iteration by default) it stays accurate out to the image corners.

        Args:
            uv_px: ``N x 2`` distorted pixel coordinates.

        Returns:
            ``N x 2`` normalized coordinates; nan rows for pixels that no point inside the
            distortion's fold maps to (and for nan input).
        """
        uv = _as_points(uv_px, 2, "uv_px")
        # Target in distorted normalized coordinates: invert the (upper-triangular) K.
        yt = (uv[..., 1] - self.cy) / self.fy
        xt = (uv[..., 0] - self.cx - self.skew * yt) / self.fx
        if not np.any(self.dist):
            return np.stack([xt, yt], axis=-1)

        r_max = self.fold_radius
        shape = xt.shape
        xt, yt = xt.ravel(), yt.ravel()
        x, y = self._inside_fold(xt, yt, np.zeros_like(xt), r_max)
        active = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
        for _ in range(_NEWTON_ITERS):
            if active.size == 0:
                break
            xa, ya = x[active], y[active]
            xd, yd = self._distort_normalized(xa, ya)
            ex, ey = xd - xt[active], yd - yt[active]
            a, b, c, d = self._jacobian(xa, ya)
            det = a * d - b * c
            with np.errstate(divide="ignore", invalid="ignore"):
                dx = (d * ex - b * ey) / det
                dy = (a * ey - c * ex) / det
            x_new, y_new = self._inside_fold(xa - dx, ya - dy, np.hypot(xa, ya), r_max)
            x[active], y[active] = x_new, y_new
            # Converged points leave the active set; the rest (incl. pixels with no preimage,
            # which never settle) keep iterating up to the cap.
            moving = ~(np.hypot(x_new - xa, y_new - ya) < 1e-15)
            active = active[moving]
        xd, yd = self._distort_normalized(x, y)
        ok = (np.hypot(xd - xt, yd - yt) < _NORMALIZE_TOL) & self._in_domain(x, y)
        xy = np.stack([np.where(ok, x, np.nan), np.where(ok, y, np.nan)], axis=-1)
        return xy.reshape(*shape, 2)

    def _in_domain(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Normalized points the model images one-to-one: inside the radial fold with a
        positive Jacobian determinant (tangential terms move the fold slightly inwards in
        some directions)."""
        # Far off-axis points (Z -> 0+) may overflow r^6; they are outside the domain anyway.
        with np.errstate(over="ignore", invalid="ignore"):
            a, b, c, d = self._jacobian(x, y)
            return (x * x + y * y < self.fold_radius**2) & (a * d - b * c > 0)

    @staticmethod
    def _inside_fold(
        x: np.ndarray, y: np.ndarray, r_prev: np.ndarray, r_max: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pull points at or past the fold back to halfway between ``r_prev`` and the fold.

        Newton near the fold can overshoot onto the outer branch, where it converges to a
        wrong root; inside, the map is monotonic and Newton converges.
        """
        r = np.hypot(x, y)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r >= r_max, 0.5 * (r_prev + r_max) / r, 1.0)
        return x * scale, y * scale

    def undistorted(self) -> CameraModel:
        """The same intrinsics with zero distortion (an ideal pinhole)."""
        return CameraModel(self.K, np.zeros(5), self.width, self.height)

    def in_image(self, uv_px: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Whether pixels fall on the sensor, at least ``margin_px`` inside its edge.

        Args:
            uv_px: ``N x 2`` pixel coordinates.
            margin_px: required distance from the border [px].

        Returns:
            ``N`` bool mask (False for nan rows).
        """
        uv = _as_points(uv_px, 2, "uv_px")
        u, v = uv[..., 0], uv[..., 1]
        lo = -0.5 + margin_px
        return (
            (u >= lo)
            & (u < self.width - 0.5 - margin_px)
            & (v >= lo)
            & (v < self.height - 0.5 - margin_px)
        )

    def _distort_normalized(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k1, k2, p1, p2, k3 = self.dist
        x2, y2, xy = x * x, y * y, x * y
        r2 = x2 + y2
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2)
        yd = y * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy
        return xd, yd

    def _jacobian(
        self, x: np.ndarray, y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """d(xd, yd)/d(x, y) as the four entries ``(dxd/dx, dxd/dy, dyd/dx, dyd/dy)``."""
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        g = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        cross = 2.0 * g * x * y + 2.0 * p1 * x + 2.0 * p2 * y
        a = radial + 2.0 * g * x * x + 2.0 * p1 * y + 6.0 * p2 * x
        d = radial + 2.0 * g * y * y + 6.0 * p1 * y + 2.0 * p2 * x
        return a, cross, cross, d

    def _to_pixels(self, xd: np.ndarray, yd: np.ndarray) -> np.ndarray:
        u = self.fx * xd + self.skew * yd + self.cx
        v = self.fy * yd + self.cy
        return np.stack([u, v], axis=-1)


def _as_points(a: np.ndarray, dim: int, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise ValueError(f"{name} must be ... x {dim} (points are rows), got shape {arr.shape}")
    return arr


# ---------------------------------------------------------------------------------------------
# Files


class _Loader(yaml.SafeLoader):
    """SafeLoader that understands OpenCV's ``!!opencv-matrix`` tags (as plain mappings)."""


def _construct_opencv(loader: yaml.SafeLoader, tag_suffix: str, node: yaml.Node) -> Any:
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)


_Loader.add_multi_constructor("tag:yaml.org,2002:opencv-", _construct_opencv)

# OpenCV < 5 writes "%YAML:1.0", which is not a valid YAML directive.
_OPENCV_HEADER = re.compile(r"\A\s*%YAML:1\.0[^\n]*\n")


def _read_yaml(path: Path) -> tuple[dict[str, Any], Literal["opencv", "ros"]]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(path, "file not found") from None
    except IsADirectoryError:
        raise ConfigError(path, "is a directory, not a camera file") from None
    except UnicodeDecodeError as e:
        raise ConfigError(path, f"not a text (UTF-8) file: {e.reason}") from None
    except OSError as e:
        raise ConfigError(path, f"cannot read: {e.strerror or e}") from None
    fmt: Literal["opencv", "ros"] = (
        "opencv" if _OPENCV_HEADER.match(text) or "!!opencv-matrix" in text else "ros"
    )
    text = _OPENCV_HEADER.sub("%YAML 1.1\n", text, count=1)
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(path, f"not valid YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a YAML mapping of keys, got {type(data).__name__}")
    return data, fmt


def _matrix(path: Path, data: dict[str, Any], key: str) -> np.ndarray:
    """A ``{rows, cols, data}`` matrix (OpenCV or ROS) as a rows x cols float array."""
    if key not in data:
        raise ConfigError(path, "missing", key=key)
    node = data[key]
    if not isinstance(node, dict):
        raise ConfigError(path, f"must be a matrix with rows, cols and data, got {node!r}", key=key)
    for field in ("rows", "cols", "data"):
        if field not in node:
            raise ConfigError(path, f"matrix has no '{field}'", key=key)
    rows, cols, values = node["rows"], node["cols"], node["data"]
    for field, n in (("rows", rows), ("cols", cols)):
        if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
            raise ConfigError(path, f"'{field}' must be a positive integer, got {n!r}", key=key)
    if not isinstance(values, list):
        raise ConfigError(path, f"'data' must be a list of numbers, got {values!r}", key=key)
    if len(values) != rows * cols:
        raise ConfigError(
            path, f"'data' has {len(values)} values but rows x cols = {rows}x{cols}", key=key
        )
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(path, f"'data' value {i} is not a number: {v!r}", key=key)
    return np.array(values, dtype=np.float64).reshape(rows, cols)


def _int(path: Path, data: dict[str, Any], key: str) -> int:
    if key not in data:
        raise ConfigError(path, "missing", key=key)
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(path, f"must be an integer number of pixels, got {v!r}", key=key)
    if v <= 0:
        raise ConfigError(path, f"must be positive, got {v}", key=key)
    return v


def load_camera(path: str | Path, expect_size: tuple[int, int] | None = None) -> CameraModel:
    """Read a camera file, OpenCV ``cv2.FileStorage`` YAML or ROS ``camera_info`` YAML.

    The format is detected from the content (``%YAML:1.0`` header or ``!!opencv-matrix`` tags
    mean OpenCV). Distortion may have 4 coefficients (k3 = 0) or 5.

    Args:
        path: the file.
        expect_size: ``(width, height)`` the caller needs; a file for another size is rejected.

    Raises:
        ConfigError: the file is missing, not YAML, lacks a key, or holds a wrong shape,
            non-finite value, non-positive focal length or image size, a principal point
            outside the image, or a size other than ``expect_size``.

    Example:
        >>> from picker.paths import data_path
        >>> load_camera(data_path("calibration", "sim_camera.yaml"), expect_size=(640, 480)).fx
        683.23
    """
    path = Path(path)
    data, fmt = _read_yaml(path)
    width = _int(path, data, "image_width")
    height = _int(path, data, "image_height")
    K = _matrix(path, data, "camera_matrix")
    if K.shape != (3, 3):
        raise ConfigError(path, f"must be 3x3, got {_shape_str(K.shape)}", key="camera_matrix")
    if fmt == "ros" and "distortion_model" in data:
        model = data["distortion_model"]
        if model != "plumb_bob":
            raise ConfigError(
                path,
                f"unsupported distortion model {model!r} (only plumb_bob: k1, k2, p1, p2, k3)",
                key="distortion_model",
            )
    if fmt == "ros":
        # Not used by the model, but a wrong shape means a damaged or mislabelled file.
        for key, shape in (("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))):
            if key in data and (m := _matrix(path, data, key)).shape != shape:
                want = _shape_str(shape)
                raise ConfigError(path, f"must be {want}, got {_shape_str(m.shape)}", key=key)
    D = _matrix(path, data, "distortion_coefficients")
    if min(D.shape) != 1 or D.size not in (4, 5):
        raise ConfigError(
            path,
            f"must be a vector of 4 or 5 values (k1, k2, p1, p2[, k3]), got {_shape_str(D.shape)}",
            key="distortion_coefficients",
        )
    dist = np.zeros(5)
    dist[: D.size] = D.ravel()
    problem = _check_model(K, dist, width, height)
    if problem is not None:
        raise ConfigError(path, problem[1], key=problem[0])
    if expect_size is not None and (width, height) != tuple(expect_size):
        raise ConfigError(
            path,
            f"image size {width}x{height} does not match the expected "
            f"{expect_size[0]}x{expect_size[1]}",
            key="image_width/image_height",
        )
    return CameraModel(K, dist, width, height)


def _num(v: float) -> str:
    # repr is the shortest string that reads back to the same float64: exact round trips.
    s = repr(float(v)) if v != 0 else "0.0"
    # PyYAML (YAML 1.1) reads "1e-05" as a string; it needs the mantissa's dot.
    if "e" in s and "." not in s:
        s = s.replace("e", ".0e")
    return s


def _comment_lines(comment: str | None) -> list[str]:
    return [f"# {line}".rstrip() for line in comment.splitlines()] if comment else []


def save_opencv_yaml(model: CameraModel, path: str | Path, comment: str | None = None) -> None:
    """Write ``model`` as OpenCV ``cv2.FileStorage`` YAML, atomically.

    Args:
        model: the camera.
        path: destination (``.yaml``).
        comment: optional text written as ``#`` lines under the header (e.g. provenance).
    """

    def matrix(name: str, m: np.ndarray) -> list[str]:
        rows, cols = m.shape
        return [
            f"{name}: !!opencv-matrix",
            f"   rows: {rows}",
            f"   cols: {cols}",
            "   dt: d",
            f"   data: [ {', '.join(_num(v) for v in m.ravel())} ]",
        ]

    lines = [
        "%YAML:1.0",
        "---",
        *_comment_lines(comment),
        f"image_width: {model.width}",
        f"image_height: {model.height}",
        *matrix("camera_matrix", model.K),
        *matrix("distortion_coefficients", model.dist.reshape(5, 1)),
    ]
    atomic_write_text(path, "\n".join(lines) + "\n")


def save_ros_yaml(
    model: CameraModel, path: str | Path, camera_name: str = "camera", comment: str | None = None
) -> None:
    """Write ``model`` as a ROS ``camera_info`` YAML (as camera_calibration_parsers does).

    The rectification is identity and the projection ``[K | 0]`` (a monocular camera).

    Args:
        model: the camera.
        path: destination (``.yaml``).
        camera_name: the ``camera_name`` field.
        comment: optional text written as ``#`` lines at the top.
    """

    def matrix(name: str, m: np.ndarray) -> list[str]:
        rows, cols = m.shape
        return [
            f"{name}:",
            f"  rows: {rows}",
            f"  cols: {cols}",
            f"  data: [{', '.join(_num(v) for v in m.ravel())}]",
        ]

    P = np.hstack([model.K, np.zeros((3, 1))])
    name = (
        camera_name if re.fullmatch(r"[A-Za-z][\w/.-]*", camera_name) else json.dumps(camera_name)
    )
    lines = [
        *_comment_lines(comment),
        f"image_width: {model.width}",
        f"image_height: {model.height}",
        f"camera_name: {name}",
        *matrix("camera_matrix", model.K),
        "distortion_model: plumb_bob",
        *matrix("distortion_coefficients", model.dist.reshape(1, 5)),
        *matrix("rectification_matrix", np.eye(3)),
        *matrix("projection_matrix", P),
    ]
    atomic_write_text(path, "\n".join(lines) + "\n")


def sim_camera() -> CameraModel:
    """The simulated camera, ``calibration/sim_camera.yaml`` (seed 003 Table 3, 640x480)."""
    from picker.paths import data_path

    return load_camera(data_path("calibration", "sim_camera.yaml"), expect_size=(640, 480))
