"""Image point features: normalized coordinates, the stacked feature vector s and the error.

A point feature is the normalized (undistorted) image point ``x = (x, y) = (X/Z, Y/Z)`` of a
3D point in the camera (optical) frame. N points stack into the 2N vector
``s = (x_1, y_1, x_2, y_2, ..., x_N, y_N)``, the row order of the stacked interaction matrix
(:func:`picker.visual_servo.interaction.interaction_matrix`). The task error is ``e = s - s*``.

Example:
    >>> cam = CameraModel(np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
    ...                   np.zeros(5), 640, 480)
    >>> f = PointFeatures.from_pixels(cam, np.array([[380.0, 240.0], [320.0, 300.0]]))
    >>> f.s
    array([0.1, 0. , 0. , 0.1])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from picker.arrays import F64
from picker.camera import CameraModel

__all__ = [
    "PointFeatures", "feature_error", "normalized_from_pixels", "rms_distance", "stack", "unstack",
]  # fmt: skip


def _points(a: ArrayLike, dim: int, name: str) -> F64:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] == 0:
        raise ValueError(f"{name} must be N x {dim} with N >= 1 (points are rows), got {arr.shape}")
    return arr


def normalized_from_pixels(camera: CameraModel, uv_px: ArrayLike) -> F64:
    """Undistorted normalized coordinates (N x 2) of distorted pixels (N x 2).

    Raises:
        ValueError: a pixel has no preimage in the camera model (nan), e.g. beyond the lens
            distortion's fold; servoing on such a point would be meaningless.
    """
    xy = camera.normalize(_points(uv_px, 2, "uv_px"))
    if not np.all(np.isfinite(xy)):
        bad = np.flatnonzero(~np.all(np.isfinite(xy), axis=1)).tolist()
        raise ValueError(f"pixels {bad} have no normalized preimage in the camera model")
    return xy


def stack(xy: ArrayLike) -> F64:
    """Stack N x 2 points into the feature vector ``s = (x1, y1, ..., xN, yN)`` (2N,)."""
    return _points(xy, 2, "xy").reshape(-1).copy()


def unstack(s: ArrayLike) -> F64:
    """Inverse of :func:`stack`: the 2N vector back to N x 2 points."""
    s = np.asarray(s, dtype=np.float64).reshape(-1)
    if s.size == 0 or s.size % 2:
        raise ValueError(f"a point feature vector has an even, positive length, got {s.size}")
    return s.reshape(-1, 2).copy()


def rms_distance(a: ArrayLike, b: ArrayLike) -> float:
    """RMS distance between corresponding points of two N x 2 sets (the alignment's error
    in pixels when both are pixels).

    Example:
        >>> rms_distance([[0.0, 0.0], [3.0, 4.0]], [[0.0, 0.0], [0.0, 0.0]])  # 0 and 5
        3.5355339059327378
    """
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def feature_error(s: ArrayLike, s_star: ArrayLike) -> F64:
    """The task error ``e = s - s*`` (2N,)."""
    s = np.asarray(s, dtype=np.float64).reshape(-1)
    s_star = np.asarray(s_star, dtype=np.float64).reshape(-1)
    if s.shape != s_star.shape:
        raise ValueError(f"s has {s.size} features but s* has {s_star.size}")
    return s - s_star


@dataclass(frozen=True, eq=False)
class PointFeatures:
    """N point features: normalized coordinates and, where known, their depths.

    Args:
        xy: N x 2 normalized undistorted coordinates.
        Z: (N,) depths along the optical axis [m], or None when unknown (the interaction
            matrix then needs a depth from elsewhere, see :mod:`picker.visual_servo.depth`).
    """

    xy: F64
    Z: F64 | None = None

    def __post_init__(self) -> None:
        xy = _points(self.xy, 2, "xy").copy()
        xy.flags.writeable = False
        object.__setattr__(self, "xy", xy)
        if self.Z is not None:
            Z = np.asarray(self.Z, dtype=np.float64).reshape(-1).copy()
            if Z.shape != (xy.shape[0],):
                raise ValueError(f"Z must have one depth per point ({xy.shape[0]}), got {Z.size}")
            Z.flags.writeable = False
            object.__setattr__(self, "Z", Z)

    @classmethod
    def from_pixels(
        cls, camera: CameraModel, uv_px: ArrayLike, Z: ArrayLike | None = None
    ) -> PointFeatures:
        """Features of measured (distorted) pixels (N x 2) through a camera model."""
        return cls(normalized_from_pixels(camera, uv_px), None if Z is None else np.asarray(Z))

    @classmethod
    def from_camera_points(cls, P_c: ArrayLike) -> PointFeatures:
        """Features of 3D points (N x 3) in the camera frame, with their true depths.

        Raises:
            ValueError: a point is not in front of the camera (Z <= 0).
        """
        P = _points(P_c, 3, "P_c")
        Z = P[:, 2]
        if not np.all(Z > 0):
            raise ValueError(
                f"points {np.flatnonzero(~(Z > 0)).tolist()} are not in front of "
                "the camera (Z <= 0)"
            )
        return cls(P[:, :2] / Z[:, None], Z)

    @property
    def n(self) -> int:
        """Number of points."""
        return int(self.xy.shape[0])

    @property
    def s(self) -> F64:
        """The stacked feature vector (2N,)."""
        return stack(self.xy)
