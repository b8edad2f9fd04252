"""A rigid target moving in the free-flying simulator: a turn about a vertical axis plus a
constant translation (seed 002's train on its circular railway is the turn alone)::

    P(t) = c + Rz(omega t) (P(0) - c) + u t          (c = (cx, cy, 0), world frame)

``omega`` [rad/s] turns the target about the vertical axis through ``c`` (negative:
clockwise seen from above, as seed 002's train), ``u`` [m/s] translates it. A point at
distance r from the axis moves at ``|omega| r`` [m/s]; seed 002: r = 0.44 m, omega =
-0.698 rad/s, 0.307 m/s.

Example:
    >>> import numpy as np
    >>> m = TargetMotion(rate=-0.698, centre=(0.54, 0.0))
    >>> P0 = np.array([[0.54 + 0.44, 0.0, 0.04]])
    >>> np.round(m.points(P0, np.pi / 2 / 0.698), 4).tolist()  # a quarter turn, clockwise
    [[0.54, -0.44, 0.04]]
    >>> round(m.speed(P0), 4)
    0.3071
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from picker.arrays import F64

__all__ = ["TargetMotion"]


@dataclass(frozen=True)
class TargetMotion:
    """The target's motion (module docstring); the default stands still.

    Attributes:
        velocity: (3,) translation u [m/s], world frame.
        rate: omega [rad/s] about the vertical axis through ``centre``.
        centre: (cx, cy) of that axis [m].
    """

    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate: float = 0.0
    centre: tuple[float, float] = (0.0, 0.0)

    @property
    def moving(self) -> bool:
        return self.rate != 0 or any(u != 0 for u in self.velocity)

    def transform(self, t: float) -> F64:
        """4x4 world motion from t = 0 to t [s]: ``P(t) = M[:3, :3] P(0) + M[:3, 3]``."""
        c = np.array([self.centre[0], self.centre[1], 0.0])
        a = self.rate * t
        M = np.eye(4)
        M[:3, :3] = [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]]
        M[:3, 3] = c - M[:3, :3] @ c + np.asarray(self.velocity) * t
        return M

    def points(self, P0: ArrayLike, t: float) -> F64:
        """The target's points (N x 3) at time t [s], from their positions at t = 0."""
        M = self.transform(t)
        return np.asarray(P0, dtype=np.float64) @ M[:3, :3].T + M[:3, 3]

    def speed(self, P0: ArrayLike) -> float:
        """Speed of the points' centroid at t = 0 [m/s]."""
        p = np.asarray(P0, dtype=np.float64).mean(axis=0)
        w = np.array([0.0, 0.0, self.rate])
        c = np.array([self.centre[0], self.centre[1], 0.0])
        return float(np.linalg.norm(np.cross(w, p - c) + np.asarray(self.velocity)))

    def with_speed(self, speed: float, P0: ArrayLike) -> TargetMotion:
        """The same path run at ``speed`` [m/s] (the centroid's; rate and velocity scaled).

        Raises:
            ValueError: the target stands still (no path to run faster), or speed < 0.
        """
        if not speed >= 0:
            raise ValueError(f"speed must be >= 0 m/s, got {speed}")
        now = self.speed(P0)
        if now == 0:
            raise ValueError("the target stands still: no path to set a speed on")
        k = speed / now
        u = self.velocity
        return replace(self, rate=self.rate * k, velocity=(u[0] * k, u[1] * k, u[2] * k))
