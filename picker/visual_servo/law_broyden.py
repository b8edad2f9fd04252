"""Uncalibrated servoing: the feature Jacobian estimated on line by Broyden's update (seed 004,
"on-line iterative estimation")::

    J(k+1) = J(k) + alpha (ds - J(k) dq) dq^T / (dq^T dq)      (J: 2N x n, ds = J dq)
    v = -lambda J^+ (s - s*)

``dq = v_meas dt`` is the command measured over the last period (camera twist, or joint
read-back) and ``ds`` the feature motion it caused. Why: no camera model, depth or mount is
needed once J is learnt, so calibration errors do not enter (seed 004: "may be useful for
unknown complex objects or unmodeled systems"). The update is the smallest change of J
(Frobenius norm) that explains the last move (secant condition ``J dq = ds`` at alpha = 1);
moves along the n axes one after the other, at alpha = 1, set J's columns exactly.

Start ("be careful to initial value J(t0)"): the nominal model ``L_hat J(q)`` at the first
cycle, or, with ``broyden_probe > 0``, ``4 n`` probing cycles (central differences: each
axis moved +d, back, -d, back; column ``(ds_+ - ds_-) / (dq_+ - dq_-)``). Safeguards
("stability impossible to demonstrate"): no update from moves under a millionth of the
probing/limit scale (noise); the command is limited by the actuation (saturation, joint
limits); when the update's relative residual ``||ds - J dq|| / ||ds||`` exceeds
``broyden_reset`` three cycles running, J starts again (probing again when it probed).

Example: the probing moves recover a linear map exactly.
    >>> import numpy as np
    >>> from picker.visual_servo.servo_law import CameraActuation, LawSettings
    >>> A = np.arange(48.0).reshape(8, 6) % 7 - 3
    >>> law = BroydenLaw(LawSettings(broyden_probe=0.01), CameraActuation(0.04))
    >>> law.reset(PointFeatures(np.zeros((4, 2)), np.ones(4)))
    >>> s, v = np.full(8, 0.1), np.zeros(6)
    >>> for _ in range(24):
    ...     v = law.command(PointFeatures(s.reshape(4, 2), np.ones(4)), np.zeros(0), v)
    ...     s = s + A @ v * 0.04
    >>> law.command(PointFeatures(s.reshape(4, 2), np.ones(4)), np.zeros(0), v).shape
    (6,)
    >>> bool(np.allclose(law.J, A))
    True
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from picker.arrays import F64
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.law_proportional import PointLaw
from picker.visual_servo.servo_law import Actuation, LawSettings

__all__ = ["BroydenLaw", "broyden_update"]

_BAD_RUN = 3  # cycles of large residual before J starts again


def broyden_update(J: F64, ds: F64, dq: F64, alpha: float) -> F64:
    """``J + alpha (ds - J dq) dq^T / (dq^T dq)`` (module docstring); J unchanged if dq = 0.

    Example:
        >>> J = broyden_update(np.zeros((2, 2)), np.array([1.0, 3.0]), np.array([0.5, 0.0]), 1)
        >>> J.tolist()   # the first column becomes ds / dq_0
        [[2.0, 0.0], [6.0, 0.0]]
    """
    n2 = float(dq @ dq)
    if n2 == 0:
        return J
    return J + alpha * np.outer(ds - J @ dq, dq) / n2


class BroydenLaw(PointLaw):
    """IBVS on a Broyden-estimated feature Jacobian (module docstring)."""

    name: ClassVar[str] = "broyden"

    def __init__(self, settings: LawSettings, actuation: Actuation) -> None:
        if not 0 < settings.broyden_alpha <= 1:
            raise ValueError(f"broyden_alpha must be in (0, 1], got {settings.broyden_alpha}")
        super().__init__(settings, actuation)
        self.J: F64 | None = None
        self.resets = 0
        self._clear()

    def _clear(self) -> None:
        self.J = None
        self._prev_s: F64 | None = None
        self._probes: list[tuple[int, float]] = []  # (axis, sign) commanded, in order
        self._seen: list[tuple[F64, F64]] = []  # (ds, dq) of each probe
        self._bad = 0

    def reset(self, s_star: PointFeatures) -> None:
        super().reset(s_star)
        self._clear()

    def _start(self, features: PointFeatures, q: F64) -> None:
        """J from the nominal model, or the probing plan."""
        n = self.actuation.jacobian(q).shape[1]
        if self.settings.broyden_probe > 0:
            self._probes = [(j, sg) for j in range(n) for sg in (1.0, -1.0, -1.0, 1.0)]
            self._seen = []
            self.J = np.zeros((features.s.size, n))
            return
        L, _ = self.task(features)
        self.J = L @ self.actuation.jacobian(q)

    def _probed(self) -> F64:
        """J's columns by central differences from the probes (+d then -d on each axis)."""
        assert self.J is not None
        J = self.J.copy()
        for j in range(J.shape[1]):
            (ds_p, dq_p), _, (ds_m, dq_m), _ = self._seen[4 * j : 4 * j + 4]
            J[:, j] = (ds_p - ds_m) / (dq_p[j] - dq_m[j])
        return J

    def _learn(self, ds: F64, dq: F64) -> None:
        """One Broyden step, with the residual watch."""
        assert self.J is not None
        st = self.settings
        scale = max(st.broyden_probe, 1e-3) * self.actuation.dt
        if float(np.max(np.abs(dq))) <= 1e-6 * scale:
            return  # no move: nothing to learn from, only noise
        residual = np.linalg.norm(ds - self.J @ dq) / max(float(np.linalg.norm(ds)), 1e-12)
        self._bad = self._bad + 1 if residual > st.broyden_reset else 0
        self.J = broyden_update(self.J, ds, dq, st.broyden_alpha)
        if self._bad >= _BAD_RUN:
            self.resets += 1
            self.J = None  # start again (from the model, or probing) on this cycle

    def command(
        self, features: PointFeatures, q: F64, measured_velocity: F64, *, q_cmd: F64 | None = None
    ) -> F64:
        _, e = self.task(features)  # e only: L is for the start
        act = self.actuation
        q_cmd = q if q_cmd is None else q_cmd
        if self._prev_s is not None and self.J is not None:
            ds = features.s - self._prev_s
            dq = np.asarray(measured_velocity, float) * act.dt
            if self._probes:
                self._seen.append((ds, dq))
                if len(self._seen) == len(self._probes):
                    self.J, self._probes = self._probed(), []
            else:
                self._learn(ds, dq)
        self._prev_s = features.s
        if self.J is None:
            self._start(features, q)
            assert self.J is not None
        if self._probes:
            j, sign = self._probes[len(self._seen)]
            v = np.zeros(self.J.shape[1])
            v[j] = sign * self.settings.broyden_probe
            return v
        return act.direct(self.J, e, self.settings.gain, q_cmd)
