"""The proportional laws: IBVS on the points and PBVS on the square's pose.

IBVS (seed 004, "basic kinematics controller")::

    v = -lambda (L_hat J(q))^+ (s - s*)        L_hat: current, desired, mean or mean_pinv

PBVS on ``s = (c*t_c, theta u)``, ``s* = 0``, both poses from the square's corners (IPPE)::

    v = -lambda (W L J(q))^+ W (c*t_c, theta u)    L = [[c*R_c, 0], [0, I]]
    W = diag(1, 1, 1, w, w, w)                     w = PBVS_ROTATION_WEIGHT_M [m/rad]

(``W`` changes nothing where the 6 rows can all be met, the free camera; see
:data:`PBVS_ROTATION_WEIGHT_M` for an arm with fewer joints.)

``J(q)`` is the actuation's camera Jacobian (the identity for the free camera). Both have one
fixed point, ``s = s*`` (zero command), and make ``e`` decrease as ``exp(-lambda t)`` while
``L_hat`` is right; a target moving with feature velocity ``ds/dt`` leaves a lag of
``(1/lambda) ds/dt`` (seed 004 "target tracking"), which :mod:`~picker.visual_servo.law_pi`
and :mod:`~picker.visual_servo.law_kalman` remove.

Example:
    >>> import numpy as np
    >>> from picker.visual_servo.servo_law import CameraActuation, LawSettings
    >>> law = IbvsLaw(LawSettings(gain=2.0, interaction="current"), CameraActuation(0.04))
    >>> law.reset(PointFeatures(np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]), np.ones(3)))
    >>> s = PointFeatures(np.array([[0.01, 0.0], [0.11, 0.0], [0.01, 0.1]]), np.ones(3))
    >>> np.round(law.command(s, np.zeros(0), np.zeros(6)), 6) + 0.0  # moves along +x
    array([0.02, 0.  , 0.  , 0.  , 0.  , 0.  ])
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from picker.arrays import F64
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.interaction import estimate_interaction
from picker.visual_servo.pose_task import pbvs_error
from picker.visual_servo.servo_law import Actuation, LawSettings

__all__ = ["PBVS_ROTATION_WEIGHT_M", "IbvsLaw", "PbvsLaw", "PointLaw"]

#: PBVS's ``theta u`` rows weigh this much [m/rad] against its ``c*t_c`` rows. With fewer
#: than 6 joints (arm4: 4, arm5: 5) the 6 rows cannot all be met, and an unweighted least-
#: squares step trades metres against radians one for one: the 1-2 deg that a mount error
#: or the square's estimated tilt leaves in ``theta u`` outweighs millimetres of position,
#: and the camera stalls off the block (bench align --law pbvs on arm4, 20 trials: 8
#: timeouts, 9.6 px off on seed 0). At 0.05 the position comes first and the rotation takes
#: what the joints have left: 20/20 (module docstring's ``W``).
PBVS_ROTATION_WEIGHT_M = 0.05
_PBVS_ROWS = np.r_[np.ones(3), np.full(3, PBVS_ROTATION_WEIGHT_M)]  # W's diagonal


class PointLaw:
    """Shared by the point-feature laws: the settings, the actuation and s*."""

    name: ClassVar[str] = ""

    def __init__(self, settings: LawSettings, actuation: Actuation) -> None:
        self.settings = settings
        self.actuation = actuation
        self.s_star: PointFeatures | None = None

    def reset(self, s_star: PointFeatures) -> None:
        """A new goal s* (its xy, and its depths Z* where the interaction choice needs them)."""
        self.s_star = s_star

    def command(
        self, features: PointFeatures, q: F64, measured_velocity: F64, *, q_cmd: F64 | None = None
    ) -> F64:
        """One control cycle (:class:`~picker.visual_servo.servo_law.ServoLaw`)."""
        raise NotImplementedError

    def task(self, features: PointFeatures) -> tuple[F64, F64]:
        """``(L_hat, e = s - s*)`` of the point features."""
        if self.s_star is None:
            raise RuntimeError(f"{self.name} law: command() before reset(s_star)")
        st = self.s_star
        L = estimate_interaction(self.settings.interaction, features.xy, features.Z, st.xy, st.Z)
        return L, features.s - st.s


class IbvsLaw(PointLaw):
    """IBVS on the point features (module docstring)."""

    name: ClassVar[str] = "ibvs"

    def command(
        self, features: PointFeatures, q: F64, measured_velocity: F64, *, q_cmd: F64 | None = None
    ) -> F64:
        L, e = self.task(features)
        return self.actuation.proportional(
            L, e, self.settings.gain, q, q if q_cmd is None else q_cmd
        )


class PbvsLaw(PointLaw):
    """PBVS on ``(c*t_c, theta u)`` from the square's estimated poses (module docstring).

    Needs ``settings.square_side`` and four features in the project's corner order
    (:mod:`picker.visual_servo.depth`).
    """

    name: ClassVar[str] = "pbvs"

    def __init__(self, settings: LawSettings, actuation: Actuation) -> None:
        if settings.square_side is None:
            raise ValueError("needs 4 points going round a square of known side (square_side)")
        super().__init__(settings, actuation)

    def command(
        self, features: PointFeatures, q: F64, measured_velocity: F64, *, q_cmd: F64 | None = None
    ) -> F64:
        if self.s_star is None:
            raise RuntimeError("pbvs law: command() before reset(s_star)")
        assert self.settings.square_side is not None
        e, L = pbvs_error(features.xy, self.s_star.xy, self.settings.square_side)
        q_cmd = q if q_cmd is None else q_cmd
        return self.actuation.proportional(
            _PBVS_ROWS[:, None] * L, _PBVS_ROWS * e, self.settings.gain, q, q_cmd
        )
