"""ArmModel: FK and Jacobians against finite differences, IK round trips and failures."""

from __future__ import annotations

import numpy as np
import pytest

from picker.dynamixel.servo_map import load_servo_map
from picker.errors import ConfigError, UnreachableError
from picker.geometry import exp_twist, inv_T, log_T, make_T, rot_y
from picker.kinematics import ArmModel
from picker.paths import data_path

ARMS = ["arm4", "arm5"]


@pytest.fixture(params=ARMS)
def arm(request) -> ArmModel:
    sm = load_servo_map(data_path("hardware", f"{request.param}.toml"))
    return ArmModel(sm.urdf, sm.joint_names)


def random_q(arm: ArmModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.8 * arm.lower, 0.8 * arm.upper)


class TestSmoke:
    def test_joints_and_gripper_locked(self, arm: ArmModel) -> None:
        assert "gripper" not in arm.joint_names
        assert arm.nq == len(arm.joint_names) in (4, 5)
        assert arm.has_frame("camera") and arm.has_frame("tool")

    def test_zero_configuration_geometry(self) -> None:
        # arm4 at q = 0: base 45 mm + waist 60 mm + upper arm 160 mm up; forearm 160 mm and
        # hand 100 mm forward (values from hardware/arm4.urdf).
        arm = ArmModel(
            data_path("hardware", "arm4.urdf"), ["waist", "shoulder", "elbow", "wrist_pitch"]
        )
        T = arm.fk(np.zeros(4), "tool")
        np.testing.assert_allclose(T[:3, 3], [0.26, 0.0, 0.265], atol=1e-12)
        # optical convention: tool z along the hand (+x of the base at q = 0)
        np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)
        Tc = arm.fk(np.zeros(4), "camera")
        np.testing.assert_allclose(inv_T(T) @ Tc[:, 3], [0.0, -0.035, -0.05, 1.0], atol=1e-12)

    def test_wrist_pitch_turns_camera_down(self) -> None:
        arm = ArmModel(
            data_path("hardware", "arm4.urdf"), ["waist", "shoulder", "elbow", "wrist_pitch"]
        )
        T = arm.fk([0.0, 0.0, 0.0, np.pi / 2], "camera")
        np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)


class TestAgainstFiniteDifferences:
    @pytest.mark.parametrize("frame", ["camera", "tool"])
    def test_local_jacobian(self, arm: ArmModel, frame: str) -> None:
        rng = np.random.default_rng(1)
        for _ in range(5):
            q = random_q(arm, rng)
            J = arm.jacobian(q, frame, "local")
            T0 = arm.fk(q, frame)
            h = 1e-6
            for k in range(arm.nq):
                dq = np.zeros(arm.nq)
                dq[k] = h
                # local twist: log(T0^-1 T(q + h e_k)) / h
                num = log_T(inv_T(T0) @ arm.fk(q + dq, frame)) / h
                np.testing.assert_allclose(J[:, k], num, atol=1e-5)

    def test_world_aligned_jacobian_linear_part(self, arm: ArmModel) -> None:
        rng = np.random.default_rng(2)
        q = random_q(arm, rng)
        J = arm.jacobian(q, "camera", "local_world_aligned")
        h = 1e-6
        for k in range(arm.nq):
            dq = np.zeros(arm.nq)
            dq[k] = h
            dp = (arm.fk(q + dq, "camera")[:3, 3] - arm.fk(q - dq, "camera")[:3, 3]) / (2 * h)
            np.testing.assert_allclose(J[:3, k], dp, atol=1e-7)


class TestIK:
    def test_round_trip_full_pose(self, arm: ArmModel) -> None:
        rng = np.random.default_rng(3)
        for _ in range(10):
            q_true = random_q(arm, rng)
            T = arm.fk(q_true, "camera")
            q = arm.ik(T, "camera", q0=arm.clamp(q_true + rng.normal(0, 0.3, arm.nq)))
            assert arm.within_limits(q)
            err = log_T(inv_T(arm.fk(q, "camera")) @ T)
            assert np.linalg.norm(err) < 1e-4

    def test_masked_target_for_four_joints(self) -> None:
        """Position + optical axis down, yaw left free: what a 4-joint arm can do."""
        arm = ArmModel(
            data_path("hardware", "arm4.urdf"), ["waist", "shoulder", "elbow", "wrist_pitch"]
        )
        R_down = np.array([[0.0, -1, 0], [-1, 0, 0], [0, 0, -1]])
        # rotate the target about its optical axis: unreachable exactly without wrist roll
        T = make_T(
            R_down @ rot_y(0.0) @ np.array([[0.8, -0.6, 0], [0.6, 0.8, 0], [0, 0, 1]]),
            [0.18, 0.05, 0.2],
        )
        with pytest.raises(UnreachableError):
            arm.ik(T, "camera", restarts=2)
        q = arm.ik(T, "camera", mask=(1, 1, 1, 1, 1, 0))
        Tq = arm.fk(q, "camera")
        np.testing.assert_allclose(Tq[:3, 3], T[:3, 3], atol=1e-5)
        np.testing.assert_allclose(Tq[:3, 2], [0.0, 0.0, -1.0], atol=1e-5)

    def test_unreachable_reports_residual(self, arm: ArmModel) -> None:
        T = make_T(np.eye(3), [1.5, 0.0, 0.3])  # 1.5 m away: far beyond a 0.4 m arm
        with pytest.raises(UnreachableError) as e:
            arm.ik(T, "tool", restarts=2)
        assert e.value.residual > 0.5
        assert "did not converge" in str(e.value)
        assert arm.within_limits(e.value.q)

    def test_respects_joint_limits(self, arm: ArmModel) -> None:
        rng = np.random.default_rng(4)
        q_true = random_q(arm, rng)
        T = arm.fk(q_true, "tool") @ exp_twist([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
        q = arm.ik(T, "tool", q0=q_true, mask=(1, 1, 1, 0, 0, 0))
        assert np.all(q >= arm.lower) and np.all(q <= arm.upper)


class TestErrors:
    def test_missing_urdf(self, tmp_path) -> None:
        with pytest.raises(ConfigError, match="not found"):
            ArmModel(tmp_path / "none.urdf")

    def test_malformed_urdf(self, tmp_path) -> None:
        p = tmp_path / "bad.urdf"
        p.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'></robot>")
        with pytest.raises(ConfigError, match="bad.urdf"):
            ArmModel(p)

    def test_unknown_joint(self) -> None:
        with pytest.raises(ConfigError, match="not in the URDF"):
            ArmModel(data_path("hardware", "arm4.urdf"), ["waist", "wrist_roll"])

    def test_bad_q_shape(self, arm: ArmModel) -> None:
        with pytest.raises(ValueError, match="entries"):
            arm.fk(np.zeros(3), "camera")

    def test_unknown_frame(self, arm: ArmModel) -> None:
        with pytest.raises(KeyError, match="no frame"):
            arm.fk(np.zeros(arm.nq), "elbow_cam")
