"""Gains (ViSP's vpAdaptiveGain), saturation (ViSP's saturateVelocities), the camera-twist
IBVS law (exponential decrease) and PBVS on (c*t_c, theta u)."""

from __future__ import annotations

import doctest
import math
from dataclasses import replace

import numpy as np
import pytest

import picker.visual_servo.gains
import picker.visual_servo.laws
from picker.geometry import inv_T, make_T, rot_x, rot_z, theta_u
from picker.paths import data_path
from picker.visual_servo.gains import AdaptiveGain, ConstantGain, as_gain
from picker.visual_servo.interaction import interaction_matrix
from picker.visual_servo.laws import ibvs_twist, pbvs_twist, saturate, saturate_twist
from picker.visual_servo.scenario import load_scenario
from picker.visual_servo.simulator import FreeFlyingCamera, ServoSimulation

# ---------------------------------------------------------------------------------------------
# smoke


@pytest.mark.parametrize("module", [picker.visual_servo.gains, picker.visual_servo.laws])
def test_docstring_examples(module) -> None:
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0


# ---------------------------------------------------------------------------------------------
# correctness vs reference


def test_adaptive_gain_is_visps_formula() -> None:
    lam0, lam_inf, slope = 4.0, 0.4, 30.0
    g = AdaptiveGain(lam0, lam_inf, slope)
    a, b, c = lam0 - lam_inf, slope / (lam0 - lam_inf), lam_inf
    assert (g.a, g.b, g.c) == (a, b, c)
    for x in (0.0, 1e-3, 0.01, 0.05, 0.1, 1.0, 10.0):
        assert g(x) == a * math.exp(-b * x) + c
    assert g(0.0) == lam0
    assert g(1e6) == lam_inf
    # lambda'(0) = -slope0 (ViSP stores the slope at zero as a positive number).
    h = 1e-7
    assert (g(h) - g(0.0)) / h == pytest.approx(-slope, rel=1e-5)
    # ViSP's defaults (vpAdaptiveGain::initFromVoid): 1.666, 0.1666, 1.666.
    visp = AdaptiveGain(1.666, 0.1666, 1.666)
    assert visp(0.5) == pytest.approx((1.666 - 0.1666) * math.exp(-1.666 / 1.4994 * 0.5) + 0.1666)
    # a == 0 (within epsilon): b = 0, a constant gain, as initStandard does.
    flat = AdaptiveGain(0.5, 0.5, 3.0)
    assert flat.b == 0.0 and flat(0.0) == flat(100.0) == 0.5


def test_constant_gain_and_as_gain() -> None:
    assert ConstantGain(0.7)(123.0) == 0.7
    assert isinstance(as_gain(2), ConstantGain) and as_gain(2)(0.0) == 2.0
    g = AdaptiveGain(1.0, 0.1, 1.0)
    assert as_gain(g) is g


def test_saturate_scales_the_whole_vector_by_the_smallest_ratio() -> None:
    v = np.array([0.1, 0.2, 0.3, math.radians(10), math.radians(-10), math.radians(20)])
    # ViSP's documented example: v_max 0.3 m/s, 10 deg/s -> wz (20 deg/s) is the worst: x 1/2.
    out = saturate_twist(v, 0.3, math.radians(10))
    np.testing.assert_allclose(out, v * 0.5, rtol=0, atol=1e-15)
    # Two components over: the smaller ratio wins (0.25 / 0.5 < 0.5 / 0.8).
    v2 = np.array([0.5, 0.0, -0.1, 0.0, 0.8, 0.0])
    np.testing.assert_allclose(saturate_twist(v2, 0.25, 0.5), v2 * 0.5)
    v3 = np.array([0.3, 0.0, 0.0, 0.0, 0.8, 0.0])
    np.testing.assert_allclose(saturate_twist(v3, 0.25, 0.5), v3 * (0.5 / 0.8))
    # Within limits (and exactly at them): unchanged.
    v4 = np.array([0.25, -0.25, 0.1, 0.5, -0.5, 0.2])
    assert np.array_equal(saturate_twist(v4, 0.25, 0.5), v4)
    # Negative limits count by magnitude; a per-component vector works too.
    assert np.array_equal(saturate([2.0, 1.0], [-1.0, 4.0]), [1.0, 0.5])


def test_ibvs_twist_is_minus_lambda_pinv_e_with_gain_at_inf_norm() -> None:
    xy = np.array([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.12]])
    L = interaction_matrix(xy, [0.5, 0.5, 0.6, 0.55])
    e = np.array([0.01, -0.02, 0.005, 0.0, 0.01, 0.01, -0.003, 0.002])
    seen: list[float] = []

    def gain(x: float) -> float:
        seen.append(x)
        return 0.7

    v = ibvs_twist(L, e, gain)
    e1 = np.linalg.pinv(L) @ e
    np.testing.assert_allclose(v, -0.7 * e1, rtol=0, atol=1e-15)
    assert seen == [pytest.approx(np.abs(e1).max(), rel=1e-15)]
    g = AdaptiveGain(4.0, 0.4, 30.0)
    np.testing.assert_allclose(ibvs_twist(L, e, g), -g(np.abs(e1).max()) * e1, atol=1e-15)


def test_error_decreases_exponentially_with_current_L_and_true_depth() -> None:
    """e_{k+1} / e_k = 1 - lambda dt: the discrete form of e_dot = -lambda e."""
    sc = load_scenario(data_path("sim", "scenarios", "visp_ibvs_4pts.toml"))
    lam, dt = 0.5, 0.04
    sc = replace(
        sc,
        gain=ConstantGain(lam),
        dt=dt,
        max_linear=math.inf,
        max_angular=math.inf,
        stop_error_norm=1e-9,
    )
    e = np.array([s.error_norm for s in ServoSimulation(sc).steps()])
    ratio = e[1:] / e[:-1]
    assert len(e) > 500
    assert np.abs(ratio - (1 - lam * dt)).max() < 1e-4
    assert np.abs(ratio[len(ratio) // 2 :] - (1 - lam * dt)).max() < 1e-6


def test_pbvs_decouples_translation_and_rotation() -> None:
    """theta decreases exactly by 1 - lambda dt per step (the exp map rotates about the same
    axis); the camera centre in the desired frame shrinks at the same rate on a near-straight
    line."""
    T_star = make_T(rot_x(math.pi), [0.2, 0.0, 0.12])
    cam = FreeFlyingCamera(T_star @ make_T(rot_z(1.0) @ rot_x(0.4), [0.05, -0.03, -0.06]))
    lam, dt = 2.0, 0.02
    theta, p = [], []
    for _ in range(400):
        D = inv_T(T_star) @ cam.T_world_camera
        theta.append(np.linalg.norm(theta_u(D[:3, :3])))
        p.append(D[:3, 3].copy())
        cam.apply(pbvs_twist(D, lam), dt)
    theta, p = np.array(theta), np.array(p)
    np.testing.assert_allclose(theta[1:] / theta[:-1], 1 - lam * dt, rtol=1e-9)
    dist = np.linalg.norm(p, axis=1)
    np.testing.assert_allclose(dist[1:] / dist[:-1], 1 - lam * dt, atol=2e-5)
    u = p[0] / dist[0]
    off_line = np.linalg.norm(p - np.outer(p @ u, u), axis=1)
    assert off_line.max() < 0.01 * dist[0]
    assert theta[-1] < 1e-6 and dist[-1] < 1e-7


def test_pbvs_twist_formula() -> None:
    R = rot_z(0.3) @ rot_x(-0.2)
    t = np.array([0.01, -0.02, 0.03])
    v = pbvs_twist(make_T(R, t), 1.5)
    np.testing.assert_allclose(v[:3], -1.5 * R.T @ t, atol=1e-15)
    np.testing.assert_allclose(v[3:], -1.5 * theta_u(R), atol=1e-15)


# ---------------------------------------------------------------------------------------------
# edge cases


def test_gain_and_law_input_errors() -> None:
    with pytest.raises(ValueError, match="positive"):
        ConstantGain(0.0)
    with pytest.raises(ValueError, match="slope0"):
        AdaptiveGain(1.0, 0.1, -1.0)
    with pytest.raises(TypeError):
        as_gain(True)
    with pytest.raises(ValueError, match="6 components"):
        saturate_twist(np.zeros(5), 1.0, 1.0)
    with pytest.raises(ValueError, match="8 x 6"):
        ibvs_twist(np.zeros((6, 6)), np.zeros(8), 1.0)
    # At the goal the twist is exactly zero (no 0/0 in the adaptive gain).
    L = interaction_matrix([[0.1, 0.1], [-0.1, 0.1], [0.0, -0.1]], 0.5)
    assert np.array_equal(ibvs_twist(L, np.zeros(6), AdaptiveGain(4, 0.4, 30)), np.zeros(6))
