"""Pinhole camera with OpenCV's lens distortion: 5 coefficients ("plumb_bob") or 8 (rational).

Conventions:
    * Camera frame is optical: z forward, x right, y down (metres).
    * Normalized coordinates ``(x, y) = (X/Z, Y/Z)`` are *undistorted*; pixels are *distorted*.
    * Pixel centres sit at integer coordinates (OpenCV), so the image covers
      ``[-0.5, width - 0.5) x [-0.5, height - 0.5)``.
    * Points are rows: ``N x 3`` camera points, ``N x 2`` normalized or pixel points. Any leading
      shape works (``... x 3 -> ... x 2``).

Distortion (OpenCV order ``k1, k2, p1, p2, k3[, k4, k5, k6]``), with ``r^2 = x^2 + y^2``::

    radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
    x' = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
    y' = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y
    u = fx x' + skew y' + cx,   v = fy y' + cy

With 5 coefficients the denominator is 1 (k4 = k5 = k6 = 0); 8 is OpenCV's
``CALIB_RATIONAL_MODEL`` (ROS ``rational_polynomial``).

The map stops being one-to-one where it folds (radially where d r_d / d r = 0, for the
sim camera's k2 = -1.2111 at r = 0.678, pulled slightly inwards by the tangential terms).
Beyond the fold points map back *inwards*, so :meth:`CameraModel.project` returns nan for them
instead of a ghost pixel; and pixels beyond the fold's image (the extreme corners of the sim
camera, about 0.3 % of the frame) have no preimage, so :meth:`CameraModel.normalize` returns
nan for them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from picker.camera.checks import DIST_SIZES, model_problem, shape_str

__all__ = ["DIST_SIZES", "CameraModel", "model_problem", "shape_str"]

_NEWTON_ITERS = 30
# Accept a Newton solution only if it reproduces the pixel this closely (normalized units,
# i.e. ~1e-7 px): far below the 1e-6 the servo loop needs, far above float64 noise.
_NORMALIZE_TOL = 1e-10


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics, distortion and image size of one camera.

    Args:
        K: 3x3 intrinsics ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
        dist: (5,) distortion ``k1, k2, p1, p2, k3`` or (8,) ``k1, k2, p1, p2, k3, k4, k5, k6``
            (OpenCV order, unitless).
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
        problem = model_problem(K, dist, self.width, self.height)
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
        names = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
        coeffs = ", ".join(f"{n}={v:g}" for n, v in zip(names, self.dist, strict=False))
        return (
            f"CameraModel({self.width}x{self.height}, fx={self.fx:g}, fy={self.fy:g}, "
            f"cx={self.cx:g}, cy={self.cy:g}, skew={self.skew:g}, {coeffs})"
        )

    @property
    def rational(self) -> bool:
        """Whether the model has the rational denominator (8 coefficients)."""
        return self.dist.size == 8

    def _coeffs(self) -> tuple[float, ...]:
        """``(k1, k2, p1, p2, k3, k4, k5, k6)``, zeros for a 5-coefficient model."""
        d = self.dist
        return tuple(float(v) for v in d) + (0.0,) * (8 - d.size)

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
        k1, k2, _, _, k3, k4, k5, k6 = self._coeffs()
        P = np.polynomial.Polynomial
        # radial(s) = N(s) / D(s), s = r^2; d/dr [r radial] = (N D + 2 s (N' D - N D')) / D^2.
        # (5 coefficients: D = 1 and this is 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3.) A pole of the
        # radial factor (D = 0) also ends the usable domain.
        N, D = P([1.0, k1, k2, k3]), P([1.0, k4, k5, k6])
        fold = N * D + 2 * P([0.0, 1.0]) * (N.deriv() * D - N * D.deriv())
        s: list[float] = []
        for poly in (fold, D):
            coeffs = poly.coef.copy()
            # Negligible terms (denormals) would send the roots to inf; they fold nothing.
            coeffs[np.abs(coeffs) < 1e-12] = 0.0
            coeffs = np.trim_zeros(coeffs, "b")
            roots = P(coeffs).roots() if coeffs.size > 1 else np.array([])
            s += [r.real for r in roots if abs(r.imag) <= 1e-12 * max(1.0, abs(r)) and r.real > 0]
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
        return CameraModel(self.K, np.zeros(self.dist.size), self.width, self.height)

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
        k1, k2, p1, p2, k3, k4, k5, k6 = self._coeffs()
        x2, y2, xy = x * x, y * y, x * y
        r2 = x2 + y2
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if self.rational:
            radial = radial / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2)
        yd = y * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy
        return xd, yd

    def _jacobian(
        self, x: np.ndarray, y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """d(xd, yd)/d(x, y) as the four entries ``(dxd/dx, dxd/dy, dyd/dx, dyd/dy)``."""
        k1, k2, p1, p2, k3, k4, k5, k6 = self._coeffs()
        r2 = x * x + y * y
        num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        g = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        radial = num
        if self.rational:
            den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
            dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
            radial = num / den
            g = (g * den - num * dden) / (den * den)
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
