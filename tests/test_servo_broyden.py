"""The Broyden law (uncalibrated servoing): the update reproduces a known linear map from
probing moves, keeps the secant condition, and the law converges with no model or a wrong
one in the free-flying simulator."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from picker.errors import ConfigError
from picker.paths import data_path
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.law_broyden import BroydenLaw, broyden_update
from picker.visual_servo.scenario import load_scenario
from picker.visual_servo.servo_law import CameraActuation, LawSettings
from picker.visual_servo.simulator import ServoSimulation

SQUARE = data_path("sim", "scenarios", "square.toml")
RNG = np.random.default_rng(7)
A = RNG.normal(size=(8, 6))  # a known linear map ds = A dq


def _probe_linear_plant(probe: float) -> BroydenLaw:
    """Run the law's probing cycles on s = s0 + A q (camera actuation, dt = 0.04)."""
    law = BroydenLaw(LawSettings(broyden_probe=probe), CameraActuation(0.04))
    law.reset(PointFeatures(np.zeros((4, 2)), np.ones(4)))
    s, v = np.full(8, 0.2), np.zeros(6)
    for _ in range(4 * 6 + 1):
        v = law.command(PointFeatures(s.reshape(4, 2), np.ones(4)), np.zeros(0), v)
        s = s + A @ v * 0.04
    return law


# ---------------------------------------------------------------------------------------------
# correctness vs reference


def test_updates_along_each_axis_reproduce_a_linear_map() -> None:
    """Seed 004's update at alpha = 1, one move per axis, from J = 0: J becomes A exactly."""
    J = np.zeros_like(A)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = 0.01 * (j + 1)
        J = broyden_update(J, A @ dq, dq, 1.0)
    np.testing.assert_allclose(J, A, atol=1e-12)


def test_the_update_keeps_the_secant_condition() -> None:
    J = RNG.normal(size=(8, 6))
    dq = RNG.normal(size=6)
    J1 = broyden_update(J, A @ dq, dq, 1.0)
    np.testing.assert_allclose(J1 @ dq, A @ dq, atol=1e-12)
    # orthogonal directions are left alone (the smallest change)
    w = RNG.normal(size=6)
    w -= (w @ dq) / (dq @ dq) * dq
    np.testing.assert_allclose(J1 @ w, J @ w, atol=1e-12)
    # alpha < 1 goes part of the way
    J_half = broyden_update(J, A @ dq, dq, 0.5)
    np.testing.assert_allclose(J_half @ dq, 0.5 * (J @ dq + A @ dq), atol=1e-12)


@pytest.mark.parametrize("probe", [0.001, 0.05])
def test_probing_moves_reproduce_a_known_linear_map(probe: float) -> None:
    law = _probe_linear_plant(probe)
    assert law.J is not None
    np.testing.assert_allclose(law.J, A, atol=1e-9)


def test_converges_from_probing_with_no_model() -> None:
    sc = replace(load_scenario(SQUARE), broyden_probe=0.01)
    summary = ServoSimulation(sc, "broyden").run()
    assert summary.converged and summary.reason == "converged"
    assert summary.translation_error < 1e-3 and summary.rotation_error < 1e-2


def test_converges_from_a_wrong_model() -> None:
    """The law starts from L(s, Z = 1 m) for a block 0.12-0.2 m away and still gets there."""
    sc = replace(load_scenario(SQUARE), depth="fixed", Z_fixed=1.0, interaction="current")
    summary = ServoSimulation(sc, "broyden").run()
    assert summary.converged and summary.translation_error < 1e-3


# ---------------------------------------------------------------------------------------------
# edge cases


def test_no_update_without_a_move() -> None:
    J = RNG.normal(size=(8, 6))
    assert broyden_update(J, np.ones(8), np.zeros(6), 1.0) is J


@pytest.mark.parametrize("alpha", [0.0, 1.5])
def test_alpha_outside_0_1_is_refused(alpha: float) -> None:
    with pytest.raises(ValueError, match="broyden_alpha must be in"):
        BroydenLaw(LawSettings(broyden_alpha=alpha), CameraActuation(0.04))


def test_bad_alpha_in_a_scenario_names_the_key(tmp_path: Path) -> None:
    bad = tmp_path / "b.toml"
    text = SQUARE.read_text()
    bad.write_text(
        text.replace('interaction = "mean"', 'interaction = "mean"\nbroyden_alpha = 2.0')
    )
    with pytest.raises(ConfigError, match=r"b\.toml.*law\.broyden_alpha.*2\.0"):
        load_scenario(bad)
