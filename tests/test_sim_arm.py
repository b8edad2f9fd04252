"""Simulated arm: servo-like motion limits, quantisation, limits, and kinematic grasping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from picker.clock import SimClock
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import ArmNotEnabledError
from picker.geometry import make_T, rot_z
from picker.kinematics import ArmModel
from picker.paths import data_path
from picker.poses import camera_down, reach_camera_pose
from picker.sim.arm import SimArm
from picker.sim.scene import load_scene
from picker.sim.world import block_pose, make_world


def make(arm: str = "arm4", world=None):
    sm = load_servo_map(data_path("hardware", f"{arm}.toml"))
    model = ArmModel(sm.urdf, sm.joint_names)
    clock = SimClock()
    a = SimArm(sm, model, clock, world)
    a.enable()
    return a, clock, sm, model


class TestMotion:
    def test_velocity_and_acceleration_limits(self) -> None:
        a, clock, sm, _ = make()
        vmax = np.array([j.max_velocity for j in sm.joints])
        amax = np.array([j.max_acceleration for j in sm.joints])
        a.command_positions([1.5, -1.0, 1.5, -1.5])
        dt = 0.005
        qs = [a.q_true]
        for _ in range(600):
            clock.sleep(dt)
            qs.append(a.q_true)
        v = np.diff(np.array(qs), axis=0) / dt
        assert np.all(np.abs(v).max(axis=0) <= vmax * 1.001)
        assert np.all(np.abs(v).max(axis=0) >= 0.9 * vmax)  # it does go at full speed
        acc = np.diff(v, axis=0) / dt
        assert np.all(np.abs(acc).max(axis=0) <= amax * 1.05)
        np.testing.assert_allclose(a.q_true, [1.5, -1.0, 1.5, -1.5], atol=1e-3)

    def test_first_order_lag(self) -> None:
        a, clock, _, _ = make()
        tick = 2 * math.pi / 4096
        a.command_positions([7 * tick, 0, 0, 0])
        clock.sleep(0.3)
        assert a.q_true[0] == pytest.approx(7 * tick, abs=1e-6)

    def test_goals_go_to_the_tick_grid(self) -> None:
        a, clock, _, _ = make()
        tick = 2 * math.pi / 4096
        a.command_positions([10.4 * tick, 0, 0, 0])
        clock.sleep(0.5)
        assert a.q_true[0] == pytest.approx(10 * tick, abs=1e-6)  # as a servo given ticks

    def test_positions_quantised_to_ticks(self) -> None:
        a, clock, sm, _ = make()
        a.command_positions([0.1234, 0.0, 0.0, 0.0])
        clock.sleep(1.0)
        q = a.read_positions()
        tick = 2 * math.pi / 4096
        assert (q[0] / tick) == pytest.approx(round(q[0] / tick), abs=1e-9)
        assert abs(q[0] - 0.1234) <= tick / 2 + 1e-6

    def test_commands_clamped_to_limits(self) -> None:
        a, clock, sm, _ = make()
        a.command_positions([10.0, -10.0, 0.0, 0.0])
        clock.sleep(5.0)
        q = a.q_true
        assert sm.joints[0].limits_rad[1] - 2e-3 < q[0] <= sm.joints[0].limits_rad[1]
        assert sm.joints[1].limits_rad[0] <= q[1] < sm.joints[1].limits_rad[0] + 2e-3

    def test_disabled_arm_refuses_and_holds(self) -> None:
        a, clock, _, _ = make()
        a.disable()
        with pytest.raises(ArmNotEnabledError):
            a.command_positions([0.5, 0, 0, 0])
        assert not a.status().torque_enabled

    def test_enable_never_jumps(self) -> None:
        a, clock, _, _ = make()
        a.command_positions([1.0, 0, 0, 0])
        clock.sleep(0.2)
        a.disable()
        q_mid = a.q_true
        a.enable()
        clock.sleep(1.0)
        np.testing.assert_allclose(a.q_true, q_mid, atol=1e-4)

    def test_deterministic(self) -> None:
        runs = []
        for _ in range(2):
            a, clock, _, _ = make()
            a.command_positions([0.7, 0.2, 0.3, -0.4])
            for _ in range(37):
                clock.sleep(0.013)
            runs.append(a.q_true)
        np.testing.assert_array_equal(runs[0], runs[1])


def world_with_block(x=0.2, y=0.0, yaw=0.0):
    w = make_world(load_scene(data_path("sim", "default.toml")), 0)
    w.blocks = w.blocks[:1]
    w.blocks[0].T_world_block = block_pose(x, y, math.atan2(y, x) + yaw, 0.03)
    return w


def go(a, clock, model, T_world_tool, q0=None):
    q = reach_camera_pose(model, T_world_tool, frame="tool", q0=q0)
    a.command_positions(q)
    clock.sleep(2.5)
    return q


@pytest.mark.parametrize("arm", ["arm4", "arm5"])
class TestGrasp:
    def test_attach_carry_and_drop_in_bin(self, arm: str) -> None:
        w = world_with_block()
        a, clock, sm, model = make(arm, w)
        b = w.blocks[0]
        x, y, z = b.T_world_block[:3, 3]
        q = go(a, clock, model, camera_down(x, y, z - 0.015, b.yaw))
        a.set_gripper(0.0)
        clock.sleep(0.5)
        assert a.held_block is b and b.held
        assert a.opening == pytest.approx(b.side)  # fingers stop on the faces
        bin_ = w.bins[0]
        go(a, clock, model, camera_down(*bin_.center, 0.08), q0=q)
        assert b.T_world_block[2, 3] > 0.09  # carried up with the hand
        a.set_gripper(0.05)
        clock.sleep(0.5)
        assert a.held_block is None and not b.held
        assert b.in_bin == bin_.name
        np.testing.assert_allclose(b.T_world_block[:3, 3], [*bin_.center, b.side], atol=2e-3)

    def test_drop_on_table_keeps_pose(self, arm: str) -> None:
        w = world_with_block()
        a, clock, sm, model = make(arm, w)
        b = w.blocks[0]
        x, y, z = b.T_world_block[:3, 3]
        q = go(a, clock, model, camera_down(x, y, z - 0.015, b.yaw))
        a.set_gripper(0.0)
        clock.sleep(0.5)
        go(a, clock, model, camera_down(0.22, 0.05, 0.1), q0=q)
        a.set_gripper(0.05)
        clock.sleep(0.5)
        assert b.in_bin is None
        np.testing.assert_allclose(b.T_world_block[:3, 3], [0.22, 0.05, 0.03], atol=2e-3)
        np.testing.assert_allclose(b.T_world_block[:3, :3], rot_z(b.yaw), atol=1e-9)

    def test_misaligned_gripper_does_not_grasp(self, arm: str) -> None:
        w = world_with_block()
        a, clock, sm, model = make(arm, w)
        b = w.blocks[0]
        x, y, z = b.T_world_block[:3, 3]
        go(a, clock, model, camera_down(x + 0.02, y, z - 0.015, b.yaw))  # 2 cm off
        a.set_gripper(0.0)
        clock.sleep(0.5)
        assert a.held_block is None
        assert a.opening == pytest.approx(0.0)


def test_block_rotated_45_deg_is_not_grasped() -> None:
    w = world_with_block(yaw=math.radians(45))
    a, clock, sm, model = make("arm4", w)
    b = w.blocks[0]
    x, y, z = b.T_world_block[:3, 3]
    go(a, clock, model, make_T(camera_down(x, y, z - 0.015)[:3, :3], [x, y, z - 0.015]))
    a.set_gripper(0.0)
    clock.sleep(0.5)
    assert a.held_block is None
