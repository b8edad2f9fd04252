"""The protocols every backend implements: Camera, Arm, Clock, Rig, and the data they exchange.

A task (alignment, pick-and-place) takes a :class:`Rig` and never asks which backend it is:
the simulated rig (in-process, deterministic sim clock), the HIL rig (the real Dynamixel
driver over a pseudo-terminal to the emulated servo bus, the simulated camera) and the real
rig (the driver on ``/dev/ttyUSB*`` and a USB camera) all satisfy the same protocols and
raise the same errors (:mod:`picker.errors`: ``ArmNotEnabledError``, ``ServoAlarm``,
``MotionTimeoutError``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, Self, runtime_checkable

import numpy as np

from picker.arrays import ImageBGR, JointVector
from picker.errors import MotionTimeoutError

if TYPE_CHECKING:
    from collections.abc import Callable

    from picker.camera import CameraModel
    from picker.dynamixel.servo_map import ServoMap
    from picker.errors import PickerError
    from picker.kinematics import ArmModel
    from picker.sim.render import FrameTruth
    from picker.sim.world import World


@dataclass(frozen=True)
class Frame:
    """One camera image.

    Attributes:
        image: BGR uint8, H x W x 3.
        t: capture time [s] on the backend's clock.
        index: frame counter since the camera opened.
    """

    image: ImageBGR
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
    torque_enabled: bool | None = None  # None where the backend does not read it back


@dataclass
class ArmStatus:
    """Per-servo state of the arm, as read back on the last cycle."""

    servos: list[ServoStatus] = field(default_factory=list)
    torque_enabled: bool = False

    @property
    def faulted(self) -> bool:
        return any(s.errors for s in self.servos)


@dataclass(frozen=True)
class GripperState:
    """The gripper as its servo measures it.

    Attributes:
        opening: measured distance between the fingers [m].
        load: squeeze, as a fraction of the servo's maximum torque: > 0 while the fingers
            press on something (closing against a block), about 0 when they move freely.
        goal: the opening commanded [m].
        moving: the servo is still travelling towards its goal.
    """

    opening: float
    load: float
    goal: float
    moving: bool


@runtime_checkable
class Clock(Protocol):
    """``now()`` [s] and ``sleep(dt)``; the only source of time for library code."""

    def now(self) -> float: ...
    def sleep(self, dt: float) -> None: ...


@runtime_checkable
class SteppedClock(Clock, Protocol):
    """Simulated time, which passes only in ``sleep``: devices ``subscribe`` to each step
    (a :class:`picker.clock.SimClock`; a wall clock is not one). Its seconds are
    simulated seconds."""

    def subscribe(self, advance: Callable[[], None]) -> None: ...


@runtime_checkable
class TruthSource(Protocol):
    """A simulated camera that knows what it rendered: ``last_truth``, the ground truth of
    its last frame (None before the first). For ``--detector truth`` and scoring."""

    @property
    def last_truth(self) -> FrameTruth | None: ...


@runtime_checkable
class WorldSource(Protocol):
    """A simulated rig (in-process or HIL): ``world``, the table it simulates (blocks,
    bins), for recordings and scoring against the truth."""

    @property
    def world(self) -> World: ...


@runtime_checkable
class Camera(Protocol):
    """A camera with its (believed) model.

    ``paced`` says whether ``read()`` itself waits for the next frame (a real camera: its
    frame period paces the loop, so the loop adds no sleep) or returns at once (the
    simulated camera renders on demand: the loop sleeps its period on the clock).
    """

    @property
    def model(self) -> CameraModel: ...
    @property
    def paced(self) -> bool: ...

    def read(self) -> Frame: ...
    def close(self) -> None: ...


@runtime_checkable
class Arm(Protocol):
    """Joint-space position control of the arm and its gripper, on any backend.

    Every command is clamped to the joint limits. Errors are those of :mod:`picker.errors`:
    ``ArmNotEnabledError`` before ``enable()``, ``ServoAlarm`` (or another ``ArmFault``)
    after a servo fault (the arm has stopped itself), ``MotionTimeoutError`` from ``move_to``.
    """

    joint_names: tuple[str, ...]

    def read_positions(self) -> JointVector: ...
    def command_positions(self, q: JointVector) -> None: ...
    def set_gripper(self, opening: float) -> None: ...
    def read_gripper(self) -> GripperState: ...
    def status(self) -> ArmStatus: ...
    def enable(self) -> None: ...
    def disable(self) -> None: ...
    def close(self) -> None: ...
    def move_to(
        self, q: JointVector, *, timeout: float = 10.0, tol: float = 0.01
    ) -> JointVector: ...
    def is_moving(self) -> bool: ...
    def stop(self) -> list[PickerError]: ...
    @property
    def faulted(self) -> PickerError | None: ...


@runtime_checkable
class Rig(Protocol):
    """One backend: its arm, camera and clock, and the models the controller uses.

    A context manager: ``with rig:`` leaves the arm stopped and the ports closed however
    the block ends.

    Attributes:
        model: the controller's kinematic model, with the calibrated camera mount.
        camera_model: the controller's camera model (calibrated intrinsics); on real
            hardware the camera's own ``model``, in a simulator possibly not the truth.
        q_home: the survey pose the rig starts in [rad].
    """

    # read-only in the protocol, so that a rig may hold a more specific arm or camera
    @property
    def arm(self) -> Arm: ...
    @property
    def camera(self) -> Camera: ...
    @property
    def clock(self) -> Clock: ...
    @property
    def model(self) -> ArmModel: ...
    @property
    def camera_model(self) -> CameraModel: ...
    @property
    def servo_map(self) -> ServoMap: ...
    @property
    def q_home(self) -> JointVector: ...

    def close(self) -> None: ...
    def __enter__(self) -> Self: ...
    def __exit__(self, *exc: object) -> None: ...


def wait_until_arrived(
    sample: Callable[[], tuple[JointVector, bool]],
    target: JointVector,
    joint_names: Sequence[str],
    clock: Clock,
    *,
    timeout: float,
    tol: float,
    period: float = 0.01,
) -> JointVector:
    """Sample until the arm has arrived at ``target``: the one ``move_to`` loop of every arm.

    Arrived means every joint within ``tol`` of its target, ``|q - target| <= tol`` [rad]
    (inclusive), and nothing moving, both from the same sample. Timed out means a sample
    that had not arrived taken ``>= timeout`` seconds after the first (inclusive), so one
    sample is always taken, even with ``timeout = 0``. Between samples the clock sleeps
    ``period`` (less near the deadline, at least 1 ms).

    Args:
        sample: one look at the arm: ``(joint angles [rad], still moving)``; a backend
            that commands every cycle sends the command in here too.
        target: where the joints were sent [rad] (already clamped to the limits).
        joint_names: to name the joint furthest off on a timeout.

    Returns:
        the joint angles of the sample that arrived [rad].

    Raises:
        MotionTimeoutError: naming the joint furthest from its target.
        ValueError: ``timeout`` or ``tol`` not a finite number >= 0 (a NaN timeout never
            ran out, a NaN or negative tolerance was never met).
    """
    for name, v in (("timeout", timeout), ("tol", tol)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"move_to: {name} must be a finite number >= 0, got {v}")
    target = np.asarray(target, dtype=float)
    t0 = clock.now()
    while True:
        pos, moving = sample()
        off = np.abs(np.asarray(pos, dtype=float) - target)
        if np.all(off <= tol) and not moving:
            return pos
        elapsed = clock.now() - t0
        if elapsed >= timeout:
            worst = int(np.argmax(off))
            raise MotionTimeoutError(
                joint_names[worst], float(pos[worst]), float(target[worst]), timeout
            )
        clock.sleep(max(min(period, timeout - elapsed), 1e-3))
