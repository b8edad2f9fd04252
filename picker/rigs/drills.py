"""Fault drills: what a real rig does to a run, done to the simulated hardware on request.

Each simulated backend has a :class:`FaultDrills` (``rig.drills``) that raises its faults
through the simulated hardware itself, so that the task meets them as it would on the real
arm: a servo's alarm arrives in the status packets (HIL) or from the simulated servo, a
stalled camera repeats its frame, a knocked block falls to the table. Benchmarks
(``picker bench soak``) and tests use them; nothing in the task knows they exist.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from picker.clock import SimClock
from picker.errors import PickerError
from picker.sim.arm import SimArm
from picker.sim.camera import SimCamera
from picker.sim.servo_bus import ServoBusEmulator


@runtime_checkable
class FaultDrills(Protocol):
    """The faults a simulated rig can be made to have (times on the rig's clock, [s])."""

    def servo_alarm(self, servo_id: int, after_s: float) -> None: ...
    def drop_port(self, seconds: float) -> None: ...
    def knock_block(self) -> None: ...
    def freeze_camera(self, on: bool = True) -> None: ...
    def cover_fiducials(self, on: bool = True) -> None: ...
    def clear(self) -> None: ...
    def watch_joints(self, fn: Callable[[np.ndarray], None]) -> None: ...


@runtime_checkable
class Drillable(Protocol):
    """A rig with fault drills."""

    @property
    def drills(self) -> FaultDrills: ...


class _CameraDrills:
    camera: SimCamera

    def freeze_camera(self, on: bool = True) -> None:
        """The camera stalls: every read repeats the next frame (``on=False`` replugs it)."""
        self.camera.freeze(on)

    def cover_fiducials(self, on: bool = True) -> None:
        """A hand over the table's fiducials (``on=False`` lifts it)."""
        self.camera.cover_fiducials(on)


class SimDrills(_CameraDrills):
    """Drills of the in-process simulated rig (its arm, camera and sim clock)."""

    def __init__(self, arm: SimArm, camera: SimCamera, clock: SimClock) -> None:
        self.arm, self.camera, self.clock = arm, camera, clock
        self._alarms: list[tuple[float, int]] = []
        clock.subscribe(self._tick)

    def servo_alarm(self, servo_id: int, after_s: float) -> None:
        """Servo ``servo_id`` overloads ``after_s`` seconds from now (mid-move when the
        arm is moving then)."""
        self._alarms.append((self.clock.now() + after_s, servo_id))

    def _tick(self) -> None:
        now = self.clock.now()
        due = [a for a in self._alarms if a[0] <= now]
        self._alarms = [a for a in self._alarms if a[0] > now]
        for _, servo_id in due:
            self.arm.inject_alarm(servo_id, "overload")

    def watch_joints(self, fn: Callable[[np.ndarray], None]) -> None:
        """Call ``fn(q)`` with the arm's true joint angles [rad] after every step of the
        sim clock (a witness of where the arm really went, for benchmarks)."""
        self.clock.subscribe(lambda: fn(self.arm.q_true))

    def drop_port(self, seconds: float) -> None:
        raise PickerError("the in-process simulated arm has no serial port to lose (use --hil)")

    def knock_block(self) -> None:
        """The held block is knocked out of the fingers and falls (nothing when empty)."""
        self.arm.slip()

    def clear(self) -> None:
        """Alarms cleared (a power cycle), camera replugged, hand lifted."""
        self._alarms.clear()
        self.arm.clear_alarms()
        self.freeze_camera(False)
        self.cover_fiducials(False)


class HilDrills(_CameraDrills):
    """Drills of the HIL rig: faults raised on the emulated bus, seen through the driver.

    Args:
        emulator: the emulated servo bus the real driver talks to.
        release_held: drops the block the emulated fingers hold, if any.
        camera: the simulated camera following the emulated joints.
    """

    def __init__(
        self,
        emulator: ServoBusEmulator,
        release_held: Callable[[], None],
        camera: SimCamera,
        joint_angles: Callable[[], np.ndarray],
    ) -> None:
        self.emulator, self._release_held, self.camera = emulator, release_held, camera
        self._joint_angles = joint_angles

    def watch_joints(self, fn: Callable[[np.ndarray], None]) -> None:
        """Call ``fn(q)`` with the joint angles the emulated servos are at [rad] after
        every motion step of the emulator (a witness of where the servos went)."""
        inner = self.emulator.on_step

        def on_step(ticks: dict[int, int]) -> None:
            if inner is not None:
                inner(ticks)
            fn(self._joint_angles())

        self.emulator.on_step = on_step

    def servo_alarm(self, servo_id: int, after_s: float) -> None:
        """The servo's own overload protection trips ``after_s`` seconds from now: the
        alarm bit in its status packets, torque off as its shutdown register says."""
        self.emulator.schedule_alarm(servo_id, "overload", after_s)

    def drop_port(self, seconds: float) -> None:
        """The USB adapter unplugged now and back ``seconds`` later (wall time)."""
        self.emulator.drop_port(seconds)

    def knock_block(self) -> None:
        self._release_held()

    def clear(self) -> None:
        """Every servo's alarm cleared and restarted (a power cycle), the port back, the
        camera replugged, the hand lifted."""
        self.emulator.restore_port()
        for servo_id in list(self.emulator.servos):
            self.emulator.clear_alarm(servo_id)
        self.freeze_camera(False)
        self.cover_fiducials(False)
