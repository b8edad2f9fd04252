"""One suite, every backend: the Arm and Rig contract on the sim arm and the HIL arm.

The HIL arm is the real Dynamixel driver (dynamixel-sdk over a pseudo-terminal) moving the
emulated servo bus; the sim arm is in-process on the sim clock. Both must behave the same
to the task code: the same typed errors, ``move_to`` that waits for arrival, gripper
feedback that tells a grasped block from an empty close.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from picker.camera import CameraModel
from picker.errors import ArmNotEnabledError, MotionTimeoutError, PickerError, ServoAlarm
from picker.interfaces import (
    Arm,
    ArmStatus,
    Camera,
    Clock,
    Frame,
    GripperState,
    Rig,
    ServoStatus,
)
from picker.sim.world import Block

#: Tool frame -> block frame for a block held square between the fingers: block z (up)
#: against the approach axis, edges along the finger faces, its centre on the tool origin.
_R_TOOL_BLOCK = np.diag([1.0, -1.0, -1.0])


@dataclass
class Backend:
    name: str
    rig: Rig
    inject_alarm: Callable[[int, str], None]
    T_world_tool: Callable[[], np.ndarray]

    @property
    def blocks(self) -> list[Block]:
        return self.rig.world.blocks  # type: ignore[attr-defined]


def _sim() -> Backend:
    from picker.rigs.sim import make_rig

    rig = make_rig(seed=3)
    return Backend("sim", rig, rig.arm.inject_alarm, lambda: rig.arm.T_world_frame("tool"))


def _hil() -> Backend:
    from picker.rigs.hil import make_hil_rig

    rig = make_hil_rig(seed=3, latency_ms=40.0)

    def inject(servo_id: int, name: str) -> None:
        rig.emulator.servos[servo_id].inject_alarm(name)

    return Backend("hil", rig, inject, lambda: rig.joints.T_world_frame("tool"))


@pytest.fixture(params=["sim", "hil"])
def backend(request: pytest.FixtureRequest) -> Iterator[Backend]:
    b = _sim() if request.param == "sim" else _hil()
    try:
        yield b
    finally:
        b.rig.close()


def _wait(rig: Rig, done: Callable[[], bool], timeout: float = 5.0) -> None:
    t0 = rig.clock.now()
    while not done():
        if rig.clock.now() - t0 > timeout:
            raise AssertionError(f"condition not met within {timeout} s")
        rig.clock.sleep(0.02)


def _settle_gripper(b: Backend) -> GripperState:
    _wait(b.rig, lambda: not b.rig.arm.read_gripper().moving)
    b.rig.clock.sleep(0.05)
    return b.rig.arm.read_gripper()


class TestContract:
    def test_backends_satisfy_the_protocols(self, backend: Backend) -> None:
        rig = backend.rig
        assert isinstance(rig, Rig)
        assert isinstance(rig.arm, Arm)
        assert isinstance(rig.camera, Camera)
        assert isinstance(rig.clock, Clock)
        assert rig.arm.joint_names == rig.servo_map.joint_names
        q = rig.arm.read_positions()
        assert q.shape == (rig.model.nq,)
        np.testing.assert_allclose(q, rig.q_home, atol=2e-3)

    def test_a_nan_gripper_opening_is_refused_alike(self, backend: Backend) -> None:
        arm = backend.rig.arm
        arm.set_gripper(0.02)
        with pytest.raises(ValueError, match="gripper opening"):
            arm.set_gripper(float("nan"))
        assert arm.read_gripper().goal == pytest.approx(0.02, abs=1e-3)
        with pytest.raises(ValueError, match="finite number >= 0"):
            arm.move_to(backend.rig.q_home, timeout=float("nan"))

    def test_commands_before_enable_raise_the_same_error(self, backend: Backend) -> None:
        arm = backend.rig.arm
        arm.disable()
        with pytest.raises(ArmNotEnabledError):
            arm.command_positions(backend.rig.q_home)
        with pytest.raises(ArmNotEnabledError):
            arm.set_gripper(0.0)
        arm.enable()
        arm.command_positions(backend.rig.q_home)  # and fine again


def _joint_vector(q: object, n: int) -> None:
    """A joint vector as the protocol promises: float ndarray, shape (n,), finite."""
    assert isinstance(q, np.ndarray) and q.dtype == np.float64 and q.shape == (n,)
    assert np.all(np.isfinite(q))


def _check_status(status: object, rig: Rig, torque: bool) -> None:
    assert isinstance(status, ArmStatus) and status.torque_enabled is torque
    assert [s.servo_id for s in status.servos] == [s.id for s in rig.servo_map.servos]
    for s, mapped in zip(status.servos, rig.servo_map.servos, strict=True):
        assert isinstance(s, ServoStatus) and s.name == mapped.name
        assert isinstance(s.servo_id, int) and isinstance(s.position, float)
        assert math.isfinite(s.position) and math.isfinite(s.temperature_c)
        assert isinstance(s.load, float) and -1.0 <= s.load <= 1.0
        assert isinstance(s.errors, tuple) and all(isinstance(e, str) for e in s.errors)
        assert s.torque_enabled in (None, torque)
    assert status.faulted is False


#: Every member of the Arm and Camera protocols, each called by the test below (a member
#: added to a protocol without a check here fails ``test_the_checks_cover_the_protocols``).
ARM_MEMBERS = {
    "joint_names", "read_positions", "command_positions", "set_gripper", "read_gripper",
    "status", "is_moving", "move_to", "faulted", "stop", "disable", "enable", "close",
}  # fmt: skip
CAMERA_MEMBERS = {"model", "paced", "read", "close"}


def test_the_checks_cover_the_protocols() -> None:
    assert set(typing._get_protocol_attrs(Arm)) == ARM_MEMBERS
    assert set(typing._get_protocol_attrs(Camera)) == CAMERA_MEMBERS


class TestProtocolSurface:
    """Every protocol method called on every backend, its return checked by type and
    shape (``isinstance`` on a runtime-checkable protocol checks only the names)."""

    def test_every_arm_member_returns_what_the_protocol_says(self, backend: Backend) -> None:
        rig, arm = backend.rig, backend.rig.arm
        n = rig.model.nq
        g = rig.servo_map.gripper
        assert isinstance(arm.joint_names, tuple) and len(arm.joint_names) == n
        assert all(isinstance(name, str) for name in arm.joint_names)
        q = arm.read_positions()
        _joint_vector(q, n)
        assert arm.command_positions(q) is None
        assert arm.set_gripper(g.max_opening / 2) is None
        grip = arm.read_gripper()
        assert isinstance(grip, GripperState)
        assert all(isinstance(v, float) for v in (grip.opening, grip.load, grip.goal))
        assert 0.0 <= grip.opening <= g.max_opening + 1e-3 and isinstance(grip.moving, bool)
        assert grip.goal == pytest.approx(g.max_opening / 2, abs=1e-3)
        _check_status(arm.status(), rig, torque=True)
        assert isinstance(arm.is_moving(), bool)
        pos = arm.move_to(q, timeout=5.0, tol=0.01)
        _joint_vector(pos, n)
        np.testing.assert_allclose(pos, q, atol=0.01)
        assert arm.faulted is None
        stopped = arm.stop()
        assert isinstance(stopped, list) and all(isinstance(e, PickerError) for e in stopped)
        assert arm.disable() is None
        _check_status(arm.status(), rig, torque=False)
        assert arm.enable() is None
        _check_status(arm.status(), rig, torque=True)
        assert arm.close() is None
        assert arm.close() is None  # and again: closing is idempotent

    def test_every_camera_member_returns_what_the_protocol_says(self, backend: Backend) -> None:
        cam = backend.rig.camera
        assert isinstance(cam.model, CameraModel) and isinstance(cam.paced, bool)
        first, second = cam.read(), cam.read()
        for f in (first, second):
            assert isinstance(f, Frame) and isinstance(f.t, float) and isinstance(f.index, int)
            assert f.image.dtype == np.uint8
            assert f.image.shape == (cam.model.height, cam.model.width, 3)
        assert second.index > first.index and second.t >= first.t
        assert cam.close() is None


class TestMotion:
    def test_move_to_waits_until_the_joints_arrive(self, backend: Backend) -> None:
        rig = backend.rig
        target = rig.q_home + np.r_[0.15, -0.1, 0.1, np.zeros(rig.model.nq - 3)]
        t0 = rig.clock.now()
        pos = rig.arm.move_to(target, timeout=5.0, tol=0.01)
        assert rig.clock.now() - t0 > 0.1  # it did wait for the motion
        assert np.all(np.abs(pos - target) <= 0.01)
        np.testing.assert_allclose(rig.arm.read_positions(), target, atol=0.01)
        assert not rig.arm.is_moving()

    def test_is_moving_right_after_a_large_command(self, backend: Backend) -> None:
        rig = backend.rig
        target = rig.q_home + np.r_[0.4, np.zeros(rig.model.nq - 1)]
        rig.arm.command_positions(target)
        rig.clock.sleep(0.03)
        assert rig.arm.is_moving()
        rig.arm.move_to(target, timeout=5.0)
        assert not rig.arm.is_moving()

    def test_move_to_times_out_with_a_typed_error(self, backend: Backend) -> None:
        rig = backend.rig
        target = rig.q_home + np.r_[0.6, np.zeros(rig.model.nq - 1)]
        with pytest.raises(MotionTimeoutError) as ei:
            rig.arm.move_to(target, timeout=0.05)
        assert ei.value.joint == rig.arm.joint_names[0]
        assert ei.value.target == pytest.approx(target[0], abs=2e-3)

    def test_commands_beyond_the_limits_are_clamped(self, backend: Backend) -> None:
        rig = backend.rig
        upper = rig.servo_map.upper
        # the joint with the least room above the home pose: the shortest move to a limit
        j = int(np.argmin(upper - rig.q_home))
        target = rig.q_home.copy()
        target[j] = upper[j] + 0.5
        pos = rig.arm.move_to(target, timeout=8.0, tol=0.01)
        assert pos[j] <= upper[j] + 1e-9
        assert pos[j] == pytest.approx(upper[j], abs=0.01)


class TestGripper:
    def test_open_gripper_reads_its_opening_and_no_load(self, backend: Backend) -> None:
        g = backend.rig.servo_map.gripper
        backend.rig.arm.set_gripper(g.max_opening)
        s = _settle_gripper(backend)
        assert s.opening == pytest.approx(g.max_opening, abs=0.001)
        assert abs(s.load) < 0.05

    def test_empty_close_runs_to_closed_with_no_load(self, backend: Backend) -> None:
        backend.rig.arm.set_gripper(0.0)
        s = _settle_gripper(backend)
        assert s.opening < 0.002
        assert abs(s.load) < 0.05
        assert not s.moving

    def test_fingers_stop_on_a_block_and_the_load_rises(self, backend: Backend) -> None:
        rig = backend.rig
        block = backend.blocks[0]
        T_tool_block = np.eye(4)
        T_tool_block[:3, :3] = _R_TOOL_BLOCK
        T_tool_block[2, 3] = -block.side / 2  # top face half a side above the tool origin
        block.T_world_block = backend.T_world_tool() @ T_tool_block
        rig.arm.set_gripper(0.0)
        s = _settle_gripper(backend)
        assert s.opening == pytest.approx(block.side, abs=0.002)
        assert s.load > 0.2
        assert block.held
        # and letting go: the fingers open freely again, the load falls away
        rig.arm.set_gripper(rig.servo_map.gripper.max_opening)
        s = _settle_gripper(backend)
        assert abs(s.load) < 0.05
        assert not block.held


class TestFaults:
    def test_an_alarm_stops_the_arm_with_a_typed_error(self, backend: Backend) -> None:
        rig = backend.rig
        sid = rig.servo_map.joints[1].id
        backend.inject_alarm(sid, "overload")
        rig.clock.sleep(0.05)
        with pytest.raises(ServoAlarm) as ei:
            rig.arm.command_positions(rig.q_home)
        assert sid in ei.value.servo_ids
        assert "overload" in ei.value.alarms[sid]
        assert rig.servo_map.joints[1].name in str(ei.value)
        assert isinstance(rig.arm.faulted, ServoAlarm)
        assert isinstance(rig.arm.stop(), list)  # best effort, never raises
        with pytest.raises(ServoAlarm):  # still faulted: no motion until enable() succeeds
            rig.arm.command_positions(rig.q_home)
