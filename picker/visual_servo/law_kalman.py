"""Estimate, predict, compensate: IBVS with the target's feature motion fed forward (seed 004
"target tracking, 2nd solution"; ViSP's ``servoViper850Point2DCamVelocityKalman``)::

    v = -lambda (L_hat J)^+ (e + (1/lambda) ds/dt_hat)
      = -lambda (L_hat J)^+ e - (L_hat J)^+ ds/dt_hat

The features move as ``ds/dt = L J(q) v + ds/dt|target``. The target's part is measured each
cycle as the feature motion minus what the camera's own measured velocity explains,
``z_k = (s_k - s_k-1) - L J v_meas dt`` (``L`` the current-feature interaction matrix,
averaged over the two ends of the period; ``v_meas`` the camera twist, or the arm's joint
read-back through its Jacobian), and filtered by :class:`ConstantVelocityKalman`. With it
``ds/dt = -lambda e`` holds again, so the lag ``(1/lambda) ds/dt`` of the proportional law
vanishes for any target whose feature velocity changes slowly. Only an estimate that stands
out of the filter's own noise is fed forward (over 4 sigma in full, none under 2 sigma): on a
still target the estimate is noise (pixel noise, encoder ticks, model errors), and fed
forward it would keep the arm moving near s* (on the arm, 0.3 px noise gave 16 px/s).

Example: the filter finds a constant velocity from noisy positions.
    >>> import numpy as np
    >>> kf = ConstantVelocityKalman(2, dt=0.04, accel=1e-4, meas=1e-3)
    >>> rng = np.random.default_rng(0)
    >>> z_prev = np.zeros(2)
    >>> for k in range(1, 300):   # positions p = w t seen with 1e-3 noise; w = (0.3, -0.1)
    ...     z = np.array([0.3, -0.1]) * 0.04 * k + rng.normal(0, 1e-3, 2)
    ...     kf.update(z - z_prev)
    ...     z_prev = z
    >>> np.round(kf.velocity, 2).tolist()
    [0.3, -0.1]
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from picker.arrays import F64
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.gains import ConstantGain, as_gain
from picker.visual_servo.interaction import interaction_matrix
from picker.visual_servo.law_proportional import PointLaw
from picker.visual_servo.servo_law import Actuation, LawSettings

__all__ = ["ConstantVelocityKalman", "KalmanLaw"]


class ConstantVelocityKalman:
    """Independent constant-velocity Kalman filters on ``dim`` coordinates.

    State per coordinate ``(p, w)``: position and velocity, ``p_k = p_k-1 + w dt``, ``w``
    driven by white acceleration of spectral density ``accel`` (``Q = accel [[dt^3/3,
    dt^2/2], [dt^2/2, dt]]``); the position is measured with noise sigma ``meas``. The
    measurement is the sum of the displacements given to :meth:`update` (so only
    differences need be observed). All coordinates share one 2x2 covariance.

    Args:
        dim: number of coordinates.
        dt: period [s].
        accel: acceleration spectral density [(unit/s^2)^2 s].
        meas: position measurement sigma [unit].
    """

    def __init__(self, dim: int, dt: float, accel: float, meas: float) -> None:
        if not (dt > 0 and accel > 0 and meas > 0):
            raise ValueError(f"dt, accel and meas must be positive, got {dt}, {accel}, {meas}")
        self.F = np.array([[1.0, dt], [0.0, 1.0]])
        self.Q = accel * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        self.R = meas**2
        self.x = np.zeros((dim, 2))
        # position known at 0 (the origin of the summed displacements); velocity unknown
        self.P = np.diag([self.R, 1e6 * self.R / dt**2])
        self._z = np.zeros(dim)

    @property
    def velocity(self) -> F64:
        """(dim,) estimated velocity [unit/s]."""
        return self.x[:, 1].copy()

    @property
    def velocity_sigma(self) -> float:
        """The filter's standard deviation of each velocity estimate [unit/s]."""
        return float(np.sqrt(self.P[1, 1]))

    def significant_velocity(self) -> F64:
        """The velocity where it stands out of the filter's noise, zero where it does not:
        each coordinate weighted by ``clip(|w| / sigma - 2, 0, 2) / 2`` (0 under 2 sigma, 1
        over 4 sigma, continuous between)."""
        w = self.velocity
        weight = np.clip(np.abs(w) / self.velocity_sigma - 2.0, 0.0, 2.0) / 2.0
        return w * weight

    def update(self, displacement: F64) -> None:
        """Predict one period, then correct with the position moved by ``displacement``."""
        self._z = self._z + np.asarray(displacement, dtype=np.float64).reshape(-1)
        self.x = self.x @ self.F.T
        P = self.F @ self.P @ self.F.T + self.Q
        K = P[:, 0] / (P[0, 0] + self.R)  # H = [1, 0]
        self.x = self.x + np.outer(self._z - self.x[:, 0], K)
        self.P = P - np.outer(K, P[0, :])


class KalmanLaw(PointLaw):
    """IBVS with the Kalman-estimated target feature velocity fed forward (module docstring)."""

    name: ClassVar[str] = "kalman"

    def __init__(self, settings: LawSettings, actuation: Actuation) -> None:
        super().__init__(settings, actuation)
        self.filter: ConstantVelocityKalman | None = None
        self._prev: tuple[PointFeatures, F64] | None = None

    def reset(self, s_star: PointFeatures) -> None:
        super().reset(s_star)
        self.filter, self._prev = None, None

    @property
    def target_velocity(self) -> F64 | None:
        """The estimated ``ds/dt|target`` (2N,) [1/s], None before the first period."""
        return None if self.filter is None else self.filter.velocity

    @property
    def feedforward(self) -> F64 | None:
        """What is fed forward: the estimate where significant
        (:meth:`ConstantVelocityKalman.significant_velocity`), None before the first period."""
        return None if self.filter is None else self.filter.significant_velocity()

    def _observe(self, features: PointFeatures, q: F64, measured_velocity: F64) -> None:
        """Feed the filter the feature motion of the last period the camera does not explain."""
        if features.Z is None:
            raise ValueError("the kalman law needs the current depths Z")
        st, act = self.settings, self.actuation
        if self._prev is not None:
            prev, q_prev = self._prev
            assert prev.Z is not None
            J0 = interaction_matrix(prev.xy, prev.Z) @ act.jacobian(q_prev)
            J1 = interaction_matrix(features.xy, features.Z) @ act.jacobian(q)
            own = 0.5 * (J0 + J1) @ np.asarray(measured_velocity, float) * act.dt
            if self.filter is None:
                self.filter = ConstantVelocityKalman(
                    features.s.size, act.dt, st.kalman_accel, st.kalman_meas
                )
            self.filter.update(features.s - prev.s - own)
        self._prev = (features, np.asarray(q, float).copy())

    def command(
        self, features: PointFeatures, q: F64, measured_velocity: F64, *, q_cmd: F64 | None = None
    ) -> F64:
        L, e = self.task(features)
        self._observe(features, q, measured_velocity)
        lam = as_gain(self.settings.gain)(float(np.max(np.abs(np.linalg.pinv(L) @ e))))
        ff = self.feedforward
        e_eff = e if ff is None else e + ff / lam
        return self.actuation.proportional(
            L, e_eff, ConstantGain(lam), q, q if q_cmd is None else q_cmd
        )
