"""The protocols every backend implements: Camera, Arm, Clock, and the data they exchange."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from picker.camera import CameraModel


@dataclass(frozen=True)
class Frame:
    """One camera image.

    Attributes:
        image: BGR uint8, H x W x 3.
        t: capture time [s] on the backend's clock.
        index: frame counter since the camera opened.
    """

    image: NDArray[np.uint8]
    t: float
    index: int


@dataclass
class ServoStatus:
    """What one servo reported in the last cycle."""

    servo_id: int
    name: str
    position: float  # rad, joint convention
    temperature_c: float = float("nan")
    load: float = float("nan")  # signed fraction of max torque, -1..1
    errors: tuple[str, ...] = ()


@dataclass
class ArmStatus:
    """Per-servo state of the arm, as read back on the last cycle."""

    servos: list[ServoStatus] = field(default_factory=list)
    torque_enabled: bool = False

    @property
    def faulted(self) -> bool:
        return any(s.errors for s in self.servos)


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float: ...
    def sleep(self, dt: float) -> None: ...


@runtime_checkable
class Camera(Protocol):
    model: CameraModel

    def read(self) -> Frame: ...
    def close(self) -> None: ...


@runtime_checkable
class Arm(Protocol):
    joint_names: tuple[str, ...]

    def read_positions(self) -> NDArray[np.float64]: ...
    def command_positions(self, q: NDArray[np.float64]) -> None: ...
    def set_gripper(self, opening: float) -> None: ...
    def status(self) -> ArmStatus: ...
    def enable(self) -> None: ...
    def disable(self) -> None: ...
    def close(self) -> None: ...
