"""Servo load and temperature for the simulated servos: plausible numbers, not constants.

A Dynamixel reports its present load (a signed fraction of the maximum torque) and its
internal temperature. The simulation sets each servo's load from what the servo is doing
(accelerating, holding a squeeze) and integrates the temperature as a first-order rise
towards ``ambient + rise_c_per_load * |load|`` with time constant ``tau_s``::

    T(t + dt) = T_inf + (T(t) - T_inf) exp(-dt / tau),   T_inf = T_amb + k |load|

between updates (the load held constant over the interval). An MX-28 squeezing a block at
full torque warms by tens of degrees over minutes, which this reproduces; it never reaches
the 70 degC overheating alarm unless the squeeze is held for a long time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping


class ServoLoadModel:
    """Per-servo present load and temperature on a simulated clock.

    Args:
        servo_ids: the servos modelled.
        ambient_c: room temperature [degC].
        tau_s: thermal time constant [s].
        rise_c_per_load: steady-state rise at full load [degC].

    Example:
        >>> m = ServoLoadModel([1, 2], ambient_c=30.0, tau_s=100.0, rise_c_per_load=40.0)
        >>> m.set_loads(0.0, {1: 1.0})
        >>> m.set_loads(100.0, {1: 1.0})
        >>> round(m.temperature(1), 2), m.temperature(2)
        (55.28, 30.0)
    """

    def __init__(
        self,
        servo_ids: Iterable[int],
        *,
        ambient_c: float = 32.0,
        tau_s: float = 300.0,
        rise_c_per_load: float = 45.0,
    ) -> None:
        self.ambient_c, self.tau_s, self.rise = ambient_c, tau_s, rise_c_per_load
        ids = list(servo_ids)
        self._load = dict.fromkeys(ids, 0.0)
        self._temp = dict.fromkeys(ids, ambient_c)
        self._t: float | None = None

    def set_loads(self, t: float, loads: Mapping[int, float]) -> None:
        """Integrate the temperatures up to time ``t`` [s], then take the new loads.

        Servos not named in ``loads`` keep theirs.
        """
        if self._t is not None and t > self._t:
            decay = math.exp(-(t - self._t) / self.tau_s)
            for sid, temp in self._temp.items():
                t_inf = self.ambient_c + self.rise * abs(self._load[sid])
                self._temp[sid] = t_inf + (temp - t_inf) * decay
        self._t = t if self._t is None else max(self._t, t)
        for sid, load in loads.items():
            self._load[sid] = max(-1.0, min(1.0, float(load)))

    def load(self, servo_id: int) -> float:
        """Present load, a signed fraction of the maximum torque (-1..1)."""
        return self._load[servo_id]

    def temperature(self, servo_id: int) -> float:
        """Present temperature [degC]."""
        return self._temp[servo_id]
