"""Control-law gains: constant, or adaptive exactly as ViSP's ``vpAdaptiveGain``.

The adaptive gain is high near convergence (fast final approach) and low far from it (no
velocity spikes at the start)::

    lambda(x) = a exp(-b x) + c,  a = lambda0 - lambda_inf,  b = slope0 / a,  c = lambda_inf

so ``lambda(0) = lambda0``, ``lambda(inf) = lambda_inf`` and ``lambda'(0) = -slope0``
(ViSP calls slope0 "the slope at zero" and stores it as a positive number). As in
``vpAdaptiveGain::initStandard``, ``b = 0`` when ``|a| <= machine epsilon`` (a constant gain).
The laws evaluate it at ``x = ||L^+ (s - s*)||_inf``, the infinity norm of the task in
velocity space (``vpServo::computeControlLaw``), not of the image error.

Example:
    >>> g = AdaptiveGain(lambda0=4.0, lambda_inf=0.4, slope0=30.0)
    >>> round(g(0.0), 12), round(g(1e9), 12)
    (4.0, 0.4)
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

__all__ = ["AdaptiveGain", "ConstantGain", "Gain", "as_gain"]


@runtime_checkable
class Gain(Protocol):
    """A gain lambda(x) [1/s] of the task's infinity norm x (velocity units)."""

    def __call__(self, x: float) -> float: ...


@dataclass(frozen=True)
class ConstantGain:
    """``lambda(x) = value`` [1/s]."""

    value: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.value) and self.value > 0):
            raise ValueError(f"gain must be a positive number, got {self.value}")

    def __call__(self, x: float) -> float:
        return float(self.value)


@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP's adaptive gain ``lambda(x) = a exp(-b x) + c`` (module docstring).

    Args:
        lambda0: gain at x = 0 [1/s].
        lambda_inf: gain as x -> infinity [1/s].
        slope0: minus the slope of lambda at x = 0 (ViSP's ``slope_at_zero``), >= 0.
    """

    lambda0: float
    lambda_inf: float
    slope0: float

    def __post_init__(self) -> None:
        for name in ("lambda0", "lambda_inf", "slope0"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        if not (self.lambda0 > 0 and self.lambda_inf > 0):
            raise ValueError(
                f"lambda0 and lambda_inf must be positive, got {self.lambda0}, {self.lambda_inf}"
            )
        if self.slope0 < 0:
            raise ValueError(f"slope0 must be >= 0 (ViSP's positive slope), got {self.slope0}")

    @property
    def a(self) -> float:
        return self.lambda0 - self.lambda_inf

    @property
    def b(self) -> float:
        a = self.a
        return 0.0 if abs(a) <= sys.float_info.epsilon else self.slope0 / a

    @property
    def c(self) -> float:
        return self.lambda_inf

    def __call__(self, x: float) -> float:
        return self.a * math.exp(-self.b * x) + self.c


def as_gain(gain: Gain | float) -> Gain:
    """A number becomes a :class:`ConstantGain`; a gain object is returned as is."""
    if isinstance(gain, bool):
        raise TypeError("a gain is a number or a Gain, not a bool")
    if isinstance(gain, int | float):
        return ConstantGain(float(gain))
    if not callable(gain):
        raise TypeError(f"a gain is a number or a Gain, got {type(gain).__name__}")
    return gain
