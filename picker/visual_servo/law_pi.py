"""The integral law: IBVS plus a sum of past errors, to catch a target moving at constant
velocity (seed 004 "target tracking, 1st solution"; seed 002's PI law, Kp and Ki)::

    v = -lambda (L_hat J)^+ e - mu (L_hat J)^+ I,     I = sum_j e_j dt     (e = s - s*)

With ``lambda = Kp`` [1/s] and ``mu = Ki`` [1/s^2] this is seed 002's PI on the feature
error (its signs: ``e = s* - s``, Kp, Ki < 0). Why: a proportional law settles on the error
that makes the command match the target's motion, a lag of ``(1/lambda) ds/dt``; the
integral supplies that command instead, so the error goes to 0 (for a constant feature
velocity; the characteristic polynomial ``p^2 + lambda p + mu`` is critically damped at
``mu = lambda^2 / 4``). The sum is kept in feature space, so it stays meaningful when
``L_hat`` changes along the way.

Anti-windup, and when the integral works:

* it switches on (latched until :meth:`PiLaw.reset`) only near convergence of the loop:
  when the RMS error is under ``integral_on_below``, or when the error changes at under
  ``settle_ratio`` of the rate ``lambda ||e||`` the proportional law imposes (the loop has
  settled on a lag rather than still converging) - never while the command is saturated;
* it does not integrate while the command is saturated (conditional integration);
* ``||mu I||_inf`` is bounded by ``integral_max``.

Example: a constant feature drift ``d``; the integral's command converges to it.
    >>> import numpy as np
    >>> from picker.visual_servo.servo_law import CameraActuation, LawSettings
    >>> st = LawSettings(gain=2.0, ki=1.0, interaction="current", integral_on_below=1.0)
    >>> law = PiLaw(st, CameraActuation(0.01))
    >>> xy_star = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    >>> law.reset(PointFeatures(xy_star, np.ones(3)))
    >>> xy = xy_star.copy()
    >>> for _ in range(3000):   # the points drift +x at 0.05/s; the camera follows (Z = 1)
    ...     v = law.command(PointFeatures(xy, np.ones(3)), np.zeros(0), np.zeros(6))
    ...     xy = xy + 0.01 * (np.array([0.05, 0.0]) - v[:2])  # x_dot = 0.05 - v_x / Z
    >>> round(float(abs(xy - xy_star).max()), 6)
    0.0
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from picker.arrays import F64
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.gains import ConstantGain, as_gain
from picker.visual_servo.law_proportional import PointLaw
from picker.visual_servo.servo_law import Actuation, LawSettings

__all__ = ["PiLaw"]


def _rms(e: F64) -> float:
    """RMS over the points of a stacked (2N,) feature vector: sqrt(mean_i |e_i|^2)."""
    return float(np.sqrt(np.sum(e**2) / (e.size // 2)))


class PiLaw(PointLaw):
    """The integral law (module docstring)."""

    name: ClassVar[str] = "pi"

    def __init__(self, settings: LawSettings, actuation: Actuation) -> None:
        if not settings.ki >= 0:
            raise ValueError(f"the pi law's ki must be >= 0, got {settings.ki}")
        super().__init__(settings, actuation)
        self.integral: F64 | None = None
        self.on = False
        self._e_prev: F64 | None = None

    def reset(self, s_star: PointFeatures) -> None:
        super().reset(s_star)
        self.integral, self.on, self._e_prev = None, False, None

    def _settled(self, e: F64, lam: float) -> bool:
        st = self.settings
        if _rms(e) <= st.integral_on_below:
            return True
        if self._e_prev is None:
            return False
        rate = _rms(e - self._e_prev) / self.actuation.dt
        return rate <= st.settle_ratio * lam * _rms(e)

    def command(
        self, features: PointFeatures, q: F64, measured_velocity: F64, *, q_cmd: F64 | None = None
    ) -> F64:
        L, e = self.task(features)
        st, act = self.settings, self.actuation
        # lambda where IBVS evaluates it: at the task's infinity norm in velocity space
        lam = as_gain(st.gain)(float(np.max(np.abs(np.linalg.pinv(L) @ e))))
        if self.integral is None:
            self.integral = np.zeros_like(e)
        if not self.on and not act.saturated:
            self.on = self._settled(e, lam)
        if self.on and not act.saturated and st.ki > 0:
            self.integral = self.integral + e * act.dt
            over = float(np.max(np.abs(st.ki * self.integral))) / st.integral_max
            if over > 1:
                self.integral = self.integral / over
        self._e_prev = e
        # -lambda J^+ (e + (mu / lambda) I) = -lambda J^+ e - mu J^+ I
        e_eff = e + (st.ki / lam) * self.integral
        return act.proportional(L, e_eff, ConstantGain(lam), q, q if q_cmd is None else q_cmd)
