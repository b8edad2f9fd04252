"""Joint-space IBVS on the arm models (pure kinematics: q += q_dot dt, camera pose from fk):
convergence when s* is reachable, convergence without oscillation to the least-squares
optimum when it is not (4-joint arm, s* turned about the optical axis), velocity and position
limits."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from picker.geometry import inv_T, make_T, rot_z, transform_points, twist_transform
from picker.kinematics import ArmModel
from picker.paths import data_path
from picker.poses import camera_down, reach_camera_pose, survey_configuration
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.interaction import estimate_interaction
from picker.visual_servo.laws import joint_ibvs

JOINTS4 = ["waist", "shoulder", "elbow", "wrist_pitch"]
DT = 0.02
# The 4 fiducial centres of a block on the table (21 mm square at (0.2, 0.03)).
_C = 0.0105
POINTS = np.array([0.2, 0.03, 0.0]) + np.array(
    [[_C, _C, 0.0], [-_C, _C, 0.0], [-_C, -_C, 0.0], [_C, -_C, 0.0]]
)


@pytest.fixture(scope="module")
def arm4() -> ArmModel:
    return ArmModel(data_path("hardware", "arm4.urdf"), JOINTS4)


@pytest.fixture(scope="module")
def arm5() -> ArmModel:
    return ArmModel(data_path("hardware", "arm5.urdf"), [*JOINTS4, "wrist_roll"])


def _features(T_world_camera: np.ndarray) -> PointFeatures:
    return PointFeatures.from_camera_points(transform_points(inv_T(T_world_camera), POINTS))


def _desired_pose(arm: ArmModel, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The nearest pose the arm reaches above the block at 12 cm, turned by yaw about the
    optical axis afterwards; and the joint angles of the unturned pose."""
    q_star = reach_camera_pose(arm, camera_down(0.2, 0.03, 0.12), q0=survey_configuration(arm))
    return arm.fk(q_star, "camera") @ make_T(rot_z(yaw), [0, 0, 0]), q_star


def _servo(
    arm: ArmModel,
    target: PointFeatures,
    steps: int,
    *,
    lam: float = 1.0,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    qdot_max: np.ndarray | None = None,
    q0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the law; returns q (steps+1 x n), q_dot (steps x n), ||s - s*|| (steps + 1)."""
    lower = arm.lower if lower is None else lower
    upper = arm.upper if upper is None else upper
    qdot_max = arm.model.velocityLimit if qdot_max is None else qdot_max
    q = survey_configuration(arm) if q0 is None else q0.copy()
    qs, qds, errs = [q.copy()], [], []
    for _ in range(steps):
        f = _features(arm.fk(q, "camera"))
        e = f.s - target.s
        errs.append(np.linalg.norm(e))
        L = estimate_interaction("current", f.xy, f.Z, target.xy, target.Z)
        qd = joint_ibvs(
            L, e, arm.jacobian(q, "camera"), np.eye(6), lam,
            q=q, dt=DT, lower=lower, upper=upper, qdot_max=qdot_max,
        )  # fmt: skip
        q = q + qd * DT
        qs.append(q.copy())
        qds.append(qd)
    errs.append(np.linalg.norm(_features(arm.fk(q, "camera")).s - target.s))
    return np.array(qs), np.array(qds), np.array(errs)


def _ls_optimum(arm: ArmModel, target: PointFeatures, q_init: np.ndarray, bounds=None):
    def residual(q: np.ndarray) -> np.ndarray:
        return _features(arm.fk(q, "camera")).s - target.s

    kw = {} if bounds is None else {"bounds": bounds}
    return least_squares(residual, q_init, xtol=1e-15, ftol=1e-15, gtol=1e-15, **kw)


# ---------------------------------------------------------------------------------------------
# smoke


def test_effector_jacobian_with_cVe_equals_the_camera_jacobian(arm4, arm5) -> None:
    """q_dot from (L cV_e eJ_e) with e = the link the camera is bolted to equals q_dot from
    the camera frame's own Jacobian (cV_e = I)."""
    for arm, link in ((arm4, "wrist_link"), (arm5, "wrist_roll_link")):
        q = survey_configuration(arm) + 0.05
        f = _features(arm.fk(q, "camera"))
        target = _features(_desired_pose(arm)[0])
        L = estimate_interaction("current", f.xy, f.Z, target.xy, target.Z)
        e = f.s - target.s
        kw = dict(q=q, dt=DT, lower=arm.lower, upper=arm.upper, qdot_max=np.full(arm.nq, 9.0))
        cVe = twist_transform(inv_T(arm.fk(q, "camera")) @ arm.fk(q, link))
        a = joint_ibvs(L, e, arm.jacobian(q, link), cVe, 0.8, **kw)
        b = joint_ibvs(L, e, arm.jacobian(q, "camera"), np.eye(6), 0.8, **kw)
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-12)  # J is ill-conditioned
        assert np.abs(a).max() > 1e-3


# ---------------------------------------------------------------------------------------------
# correctness vs reference


@pytest.mark.parametrize(("arm_name", "yaw"), [("arm4", 0.0), ("arm5", 0.0), ("arm5", 0.4)])
def test_converges_when_s_star_is_reachable(request, arm_name: str, yaw: float) -> None:
    arm = request.getfixturevalue(arm_name)
    T_star, _ = _desired_pose(arm, yaw)
    _, _, errs = _servo(arm, _features(T_star), 600)
    assert errs[0] > 0.2
    assert errs[-1] < 1e-5  # normalized units: ~7e-3 px at f = 683 px
    assert np.all(np.diff(errs) <= 1e-12)


@pytest.mark.parametrize("yaw", [0.3, -0.5])
def test_4_joint_arm_settles_at_the_least_squares_optimum(arm4, yaw: float) -> None:
    """No wrist roll: s* turned about the optical axis is out of reach. The law converges,
    monotonically and without oscillating, to the configuration minimising ||s - s*||."""
    T_star, q_star = _desired_pose(arm4, yaw)
    target = _features(T_star)
    qs, qds, errs = _servo(arm4, target, 600)
    ls = _ls_optimum(arm4, target, q_star)
    best = np.linalg.norm(ls.fun)
    assert best > 0.05  # truly unreachable
    assert errs[-1] == pytest.approx(best, rel=1e-6)
    np.testing.assert_allclose(qs[-1], ls.x, atol=1e-3)
    assert np.all(np.diff(errs) <= 1e-12)  # never increases
    assert np.abs(qds[-1]).max() < 1e-3  # it has stopped, not circling
    # No chattering: each joint velocity changes sign at most once after the start.
    assert (np.diff(np.sign(qds[20:]), axis=0) != 0).sum(axis=0).max() <= 1
    # At the optimum the gradient of ||e||^2 vanishes: J^T e = 0.
    f = _features(arm4.fk(qs[-1], "camera"))
    J = estimate_interaction("current", f.xy, f.Z, target.xy, target.Z) @ arm4.jacobian(
        qs[-1], "camera"
    )
    assert np.abs(J.T @ (f.s - target.s)).max() < 1e-4 * errs[0]


def test_joint_velocity_limits_scale_the_whole_vector(arm5) -> None:
    T_star, _ = _desired_pose(arm5, 0.4)
    target = _features(T_star)
    limit = np.full(arm5.nq, 0.3)
    qs, qds, errs = _servo(arm5, target, 900, qdot_max=limit)
    assert np.abs(qds).max() <= 0.3 + 1e-12
    saturated = np.abs(qds).max(axis=1) > 0.3 - 1e-9
    assert saturated[:10].all() and not saturated[-100:].any()
    assert errs[-1] < 1e-5
    # A saturated command is the unsaturated one scaled: same direction.
    q = qs[0]
    f = _features(arm5.fk(q, "camera"))
    L = estimate_interaction("current", f.xy, f.Z, target.xy, target.Z)
    args = (L, f.s - target.s, arm5.jacobian(q, "camera"), np.eye(6), 1.0)
    kw = dict(q=q, dt=DT, lower=arm5.lower, upper=arm5.upper)
    free = joint_ibvs(*args, **kw, qdot_max=np.full(arm5.nq, 1e9))
    np.testing.assert_allclose(qds[0], free * (0.3 / np.abs(free).max()), atol=1e-12)


def test_joint_position_limits_hold_and_the_rest_compensate(arm5) -> None:
    """Wrist roll capped below what s* needs: it stops exactly at its cap, never beyond,
    and the other joints settle at the optimum of the capped problem."""
    T_star, q_star = _desired_pose(arm5, 0.4)
    target = _features(T_star)
    upper = arm5.upper.copy()
    upper[4] = 0.2
    qs, _, errs = _servo(arm5, target, 800, upper=upper)
    assert qs[:, 4].max() <= 0.2 + 1e-12
    assert qs[-1, 4] == pytest.approx(0.2, abs=1e-12)
    assert np.all(qs >= arm5.lower) and np.all(qs <= upper + 1e-12)
    ls = _ls_optimum(arm5, target, np.minimum(q_star, upper - 1e-6), (arm5.lower, upper))
    assert errs[-1] == pytest.approx(np.linalg.norm(ls.fun), rel=1e-4)
    assert np.all(np.diff(errs) <= 1e-12)


# ---------------------------------------------------------------------------------------------
# edge cases


def test_joint_outside_its_range_is_not_pushed_further(arm4) -> None:
    """A joint that starts past its upper limit may only come back, whatever the task."""
    q0 = survey_configuration(arm4)
    upper = arm4.upper.copy()
    upper[1] = q0[1] - 0.05  # the shoulder starts 0.05 rad past its (shrunk) limit
    T_star, _ = _desired_pose(arm4)
    qs, qds, _ = _servo(arm4, _features(T_star), 200, upper=upper, q0=q0)
    assert np.all(qds[:, 1] <= 1e-15)
    assert np.all(np.diff(qs[:, 1]) <= 1e-15)


def test_joint_ibvs_rejects_inconsistent_shapes(arm4) -> None:
    q = survey_configuration(arm4)
    L, J = np.zeros((8, 6)), arm4.jacobian(q, "camera")
    kw = dict(q=q, lower=arm4.lower, upper=arm4.upper, qdot_max=np.ones(4))
    with pytest.raises(ValueError, match="shapes disagree"):
        joint_ibvs(L, np.zeros(6), J, np.eye(6), 1.0, dt=DT, **kw)
    with pytest.raises(ValueError, match="dt"):
        joint_ibvs(L, np.zeros(8), J, np.eye(6), 1.0, dt=0.0, **kw)
