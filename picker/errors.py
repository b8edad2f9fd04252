"""Typed exceptions raised by the library; only the CLI turns them into messages.

One set for every backend: the simulated arm, the HIL rig and the real arm raise the same
:class:`ArmNotEnabledError`, :class:`ServoAlarm` and :class:`MotionTimeoutError`, so the
task code never asks which backend it runs on.
"""

from __future__ import annotations

from collections.abc import Mapping


class PickerError(Exception):
    """Base class of every error the library raises on purpose."""


class ConfigError(PickerError):
    """A configuration or data file is missing, malformed or inconsistent.

    The message names the file, the key (where there is one) and the problem.
    """

    def __init__(self, path: object, problem: str, key: str | None = None) -> None:
        self.path = str(path)
        self.key = key
        self.problem = problem
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {problem}")


class OutputError(PickerError):
    """An output file cannot be written: a wrong extension, a folder that is a file, no
    permission, a full disk. Raised before long work starts where the destination is known.
    """


class UnreachableError(PickerError):
    """Inverse kinematics could not reach the target within tolerance."""

    def __init__(self, message: str, *, residual: float, q: object) -> None:
        self.residual = residual
        self.q = q
        super().__init__(message)


def servo_label(servo_id: int, names: Mapping[int, str] | None = None) -> str:
    """``"3 (elbow)"``: a servo as messages name it."""
    name = (names or {}).get(servo_id)
    return f"{servo_id} ({name})" if name else str(servo_id)


class ArmError(PickerError):
    """Base of the arm's errors, the same on every backend."""


class ArmNotEnabledError(ArmError):
    """A motion command reached the arm while its torque is off (call ``enable()``)."""


class ArmFault(ArmError):
    """The arm stopped itself (``on_stop``) because of a fault; it stays faulted until
    ``enable()`` succeeds again.

    Attributes:
        servo_ids: the servos the fault concerns (empty for the bus as a whole).
    """

    servo_ids: tuple[int, ...] = ()


class ServoAlarm(ArmFault):
    """One or more servos raised a hardware alarm; the arm has been stopped.

    Attributes:
        alarms: servo ID -> alarm names, e.g. ``{2: ("overload",)}``.
    """

    def __init__(
        self, alarms: Mapping[int, tuple[str, ...]], names: Mapping[int, str] | None = None
    ) -> None:
        self.alarms = dict(alarms)
        self.servo_ids = tuple(self.alarms)
        parts = [f"servo {servo_label(i, names)}: {', '.join(a)}" for i, a in self.alarms.items()]
        super().__init__("servo alarm, arm stopped: " + "; ".join(parts))


class MotionTimeoutError(ArmError):
    """``move_to`` did not arrive within its timeout (the arm holds where it is).

    Attributes:
        joint: the joint furthest from its target.
        position: where it is [rad].
        target: where it was sent [rad].
        timeout: the time allowed [s].
    """

    def __init__(self, joint: str, position: float, target: float, timeout: float) -> None:
        self.joint, self.position, self.target, self.timeout = joint, position, target, timeout
        super().__init__(
            f"joint {joint} at {position:.3f} rad did not reach {target:.3f} rad "
            f"within {timeout:g} s"
        )
