"""The servo laws by name: the one list the CLI's ``--law`` choices, ``AlignConfig.law`` and
the scenario files' ``[law] name`` read.

Example:
    >>> LAW_NAMES
    ('ibvs', 'pbvs', 'pi', 'kalman', 'broyden')
    >>> check_law_name("pid", "AlignConfig.law")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: AlignConfig.law: unknown alignment law 'pid'; expected one of ibvs, pbvs, ...
"""

from __future__ import annotations

from picker.visual_servo.law_broyden import BroydenLaw
from picker.visual_servo.law_kalman import KalmanLaw
from picker.visual_servo.law_pi import PiLaw
from picker.visual_servo.law_proportional import IbvsLaw, PbvsLaw, PointLaw
from picker.visual_servo.servo_law import Actuation, LawSettings, ServoLaw

__all__ = ["LAWS", "LAW_HELP", "LAW_NAMES", "check_law_name", "make_law"]

#: name -> class; the default law is the first.
LAWS: dict[str, type[PointLaw]] = {
    IbvsLaw.name: IbvsLaw,
    PbvsLaw.name: PbvsLaw,
    PiLaw.name: PiLaw,
    KalmanLaw.name: KalmanLaw,
    BroydenLaw.name: BroydenLaw,
}

#: The law names, the default first.
LAW_NAMES: tuple[str, ...] = tuple(LAWS)

#: One line per law, for ``--help``.
LAW_HELP: str = (
    "ibvs: -lambda L^+ (s - s*) on the points; pbvs: the same on the square's pose "
    "(c*t_c, theta u); pi: ibvs plus an integral term (moving targets); kalman: ibvs plus "
    "the target's feature motion estimated by a Kalman filter, fed forward; broyden: ibvs "
    "on a feature Jacobian learnt on line by Broyden's update (no model needed)"
)


def check_law_name(name: str, where: str) -> str:
    """``name`` if it is a registered law, else a ValueError naming ``where`` and the value."""
    if name not in LAWS:
        raise ValueError(
            f"{where}: unknown alignment law {name!r}; expected one of {', '.join(LAW_NAMES)}"
        )
    return name


def make_law(name: str, settings: LawSettings, actuation: Actuation) -> ServoLaw:
    """A new law ``name`` with these settings, driving ``actuation``.

    Raises:
        ValueError: unknown name, or settings the law cannot use (e.g. pbvs without a square).
    """
    law: ServoLaw = LAWS[check_law_name(name, "law")](settings, actuation)
    return law
