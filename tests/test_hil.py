"""Hardware in the loop: real driver -> pty -> emulated servos -> simulated arm and camera."""

from __future__ import annotations

import time

import numpy as np
import pytest

from picker.geometry import inv_T, log_T
from picker.poses import camera_down, reach_camera_pose
from picker.rigs.hil import make_hil_rig

# The HIL rig runs on the wall clock: the emulator's thread moves the servos in real time.
pytestmark = pytest.mark.realtime


def wait_until_reached(rig, q, timeout=6.0, tol=3e-3) -> np.ndarray:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        q_now = rig.arm.read_positions()
        if np.abs(q_now - q).max() < tol:
            return q_now
        time.sleep(0.05)
    raise AssertionError(f"arm did not reach {q} (at {q_now})")


@pytest.mark.parametrize("arm", ["arm4", "arm5"])
def test_driver_moves_what_the_camera_sees(arm: str) -> None:
    with make_hil_rig(None, 1, arm=arm, latency_ms=100.0) as rig:
        # safe start: the emulated arm is still in the survey pose it started in
        np.testing.assert_allclose(rig.arm.read_positions(), rig.q_home, atol=2e-3)
        before, truth0 = rig.camera.read_with_truth()
        q = rig.q_home.copy()
        q[0] += 0.15  # turn the waist
        rig.arm.command_positions(q)
        wait_until_reached(rig, q)
        time.sleep(0.05)
        after, truth1 = rig.camera.read_with_truth()
        T_expected = rig.model.fk(q, "camera")
        err = log_T(inv_T(truth1.T_world_camera) @ T_expected)
        assert np.linalg.norm(err) < 5e-3  # within a tick or two of the commanded pose
        # the blocks moved across the image the way the waist turned the camera
        shift = truth1.blocks[0].fiducials_px.mean(0) - truth0.blocks[0].fiducials_px.mean(0)
        assert np.linalg.norm(shift) > 20
        assert np.abs(after.image.astype(int) - before.image.astype(int)).mean() > 3


def test_grasp_through_the_driver() -> None:
    with make_hil_rig(None, 2, arm="arm4", latency_ms=100.0) as rig:
        b = rig.world.blocks[0]
        x, y, z = b.T_world_block[:3, 3]
        q = reach_camera_pose(
            rig.model, camera_down(x, y, z - 0.015, b.yaw), frame="tool", q0=rig.q_home
        )
        rig.arm.command_positions(q)
        wait_until_reached(rig, q)
        rig.arm.set_gripper(0.0)
        t0 = time.monotonic()
        while rig.joints.grasp.held is None and time.monotonic() - t0 < 3.0:
            rig.arm.read_positions()
            time.sleep(0.05)
        assert rig.joints.grasp.held is b
        # The fingers stalled on the block's faces, squeezing (the emulator's obstacle hook).
        t0 = time.monotonic()
        while (s := rig.arm.read_gripper()).moving and time.monotonic() - t0 < 3.0:
            time.sleep(0.05)
        assert s.opening == pytest.approx(b.side, abs=1e-3) and s.goal == 0.0
        assert s.load > 0.5
        q_up = q.copy()
        q_up[1] -= 0.3  # lift with the shoulder
        rig.arm.command_positions(q_up)
        wait_until_reached(rig, q_up)
        assert b.T_world_block[2, 3] > 0.05  # carried
