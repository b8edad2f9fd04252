"""The servo-law protocol: a law is an object with its own state, reset on a new s*.

Every law (:mod:`~picker.visual_servo.law_registry` lists them) is used the same way, in the
free-flying camera simulator and in the arm's aligner::

    law.reset(s_star)                                   # a new goal: forget the old state
    v = law.command(features, q, measured_velocity)     # once per control cycle

What the velocity drives is the law's :class:`Actuation`: the free camera's twist
(:class:`CameraActuation`, ``n = 6``) or the arm's joints (:class:`JointActuation`). Both give
the camera twist a unit command produces (``jacobian(q)``, 6 x n) and turn a task into a
limited command, ``v = -lambda (L_hat jacobian(q))^+ e`` (:meth:`Actuation.proportional`), so
every law is written once for both.

Example:
    >>> import numpy as np
    >>> from picker.visual_servo.features import PointFeatures
    >>> from picker.visual_servo.law_registry import make_law
    >>> law = make_law("ibvs", LawSettings(gain=1.0, interaction="current"), CameraActuation(0.04))
    >>> s_star = PointFeatures(np.array([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1]]), np.ones(3))
    >>> law.reset(s_star)
    >>> bool(np.all(law.command(s_star, np.zeros(0), np.zeros(6)) == 0))  # at s = s*: still
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from picker.arrays import F64
from picker.kinematics import ArmModel
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.gains import Gain
from picker.visual_servo.laws import ibvs_twist, joint_ibvs, saturate_twist

__all__ = ["Actuation", "CameraActuation", "JointActuation", "LawSettings", "ServoLaw"]


@runtime_checkable
class ServoLaw(Protocol):
    """A visual-servoing control law with its own state (integral, filter, Jacobian estimate).

    ``reset(s_star)`` starts a new goal; ``command(features, q, measured_velocity)`` is one
    control cycle: the current features (normalized xy and the depths the law uses), the
    measured joint positions ``q`` (empty for the free camera) and the velocity measured over
    the last period (camera twist, or joint read-back ``(q_k - q_k-1) / dt``), in the
    actuation's units. ``q_cmd`` is where an integrated joint command stands (joint limits are
    checked from there; ``q`` when None). Returns the command (m/s, rad/s; or rad/s per joint).
    """

    name: ClassVar[str]

    def reset(self, s_star: PointFeatures) -> None: ...

    def command(
        self,
        features: PointFeatures,
        q: F64,
        measured_velocity: F64,
        *,
        q_cmd: F64 | None = None,
    ) -> F64: ...


class Actuation(Protocol):
    """What a law's command drives. ``dt`` [s] is the control period; ``saturated`` says
    whether the last :meth:`proportional` command was cut by a limit (for anti-windup)."""

    dt: float
    saturated: bool

    def jacobian(self, q: F64) -> F64:
        """6 x n: the camera twist (camera frame) per unit command at ``q``."""
        ...

    def proportional(self, L: F64, e: F64, gain: Gain | float, q: F64, q_cmd: F64) -> F64:
        """``v = -lambda (L jacobian(q))^+ e`` within the limits."""
        ...

    def direct(self, J: F64, e: F64, gain: Gain | float, q_cmd: F64) -> F64:
        """``v = -lambda J^+ e`` for a feature Jacobian J (2N x n) given whole (estimated)."""
        ...


@dataclass
class CameraActuation:
    """A free-flying camera: the command is its twist (v, w) [m/s, rad/s], saturated as
    ViSP's ``vpRobot::saturateVelocities`` does (one limit for the linear components, one for
    the angular ones; inf: none)."""

    dt: float
    max_linear: float = math.inf
    max_angular: float = math.inf
    saturated: bool = False

    def jacobian(self, q: F64) -> F64:
        return np.eye(6)

    def proportional(self, L: F64, e: F64, gain: Gain | float, q: F64, q_cmd: F64) -> F64:
        v = ibvs_twist(L, e, gain)
        out = saturate_twist(v, self.max_linear, self.max_angular)
        self.saturated = not np.array_equal(out, v)
        return out

    def direct(self, J: F64, e: F64, gain: Gain | float, q_cmd: F64) -> F64:
        return self.proportional(J, e, gain, q_cmd, q_cmd)  # J plays L: the twist is the command


@dataclass
class JointActuation:
    """The arm's joints: :func:`~picker.visual_servo.laws.joint_ibvs` with the model's joint
    limits, the velocity limits ``qdot_max`` [rad/s] and DLS ``damping``; the camera twist
    of a joint velocity is the model's camera-frame Jacobian ``ArmModel.jacobian(q,
    "camera", "local")``."""

    model: ArmModel
    qdot_max: F64
    dt: float
    damping: float = 1e-3
    saturated: bool = False

    def jacobian(self, q: F64) -> F64:
        return self.model.jacobian(q, "camera", "local")

    def proportional(self, L: F64, e: F64, gain: Gain | float, q: F64, q_cmd: F64) -> F64:
        return self._joint_ibvs(L, e, self.jacobian(q), np.eye(6), gain, q_cmd)

    def direct(self, J: F64, e: F64, gain: Gain | float, q_cmd: F64) -> F64:
        n = J.shape[1]
        return self._joint_ibvs(J, e, np.eye(n), np.eye(n), gain, q_cmd)

    def _joint_ibvs(
        self, L: F64, e: F64, eJe: F64, cVe: F64, gain: Gain | float, q_cmd: F64
    ) -> F64:
        q_dot = joint_ibvs(
            L, e, eJe, cVe, gain, q=q_cmd, dt=self.dt, lower=self.model.lower,
            upper=self.model.upper, qdot_max=self.qdot_max, damping=self.damping,
        )  # fmt: skip
        self.saturated = bool(np.any(np.abs(q_dot) >= self.qdot_max * (1 - 1e-9)))
        return q_dot


@dataclass(frozen=True)
class LawSettings:
    """Every law's parameters (each law reads its own; SI units, features normalized).

    Attributes:
        gain: lambda [1/s] (constant or adaptive), the proportional gain of every law.
        interaction: the ``L_hat`` choice (``current``, ``desired``, ``mean``, ``mean_pinv``).
        square_side: the fiducial square's side [m]; PBVS estimates poses from it.
        ki: the integral law's mu [1/s^2] (seed 002's Ki; its Kp is ``gain``).
        integral_on_below: the integral switches on once the RMS feature error is under this
            (normalized) ...
        settle_ratio: ... or once the error changes at under this fraction of the rate
            ``lambda ||e||`` the proportional law imposes (the loop settled on a lag).
        integral_max: bound on ``||mu sum(e_j) dt||_inf`` (normalized feature velocity, 1/s).
        kalman_accel: the Kalman law's process noise, the spectral density of the target's
            feature acceleration [(1/s^2)^2 s].
        kalman_meas: its measurement noise, sigma of one feature coordinate (normalized).
        broyden_alpha: the Broyden law's update gain alpha (0 < alpha <= 1).
        broyden_probe: its probing speed (command units: m/s and rad/s, or rad/s per joint):
            0 starts from the nominal model ``L_hat J(q)``, > 0 from probing moves.
        broyden_reset: it starts again when the update's relative residual stays over this.
    """

    gain: Gain | float = 1.0
    interaction: str = "mean"
    square_side: float | None = None
    ki: float = 1.5
    integral_on_below: float = 0.0
    settle_ratio: float = 0.25
    integral_max: float = math.inf
    kalman_accel: float = 0.01
    kalman_meas: float = 1.5e-3
    broyden_alpha: float = 0.5
    broyden_probe: float = 0.0
    broyden_reset: float = 0.8
