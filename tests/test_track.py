"""Moving targets in the free-flying simulator: the proportional law's lag (1/lambda) ds/dt,
the integral law removing it, the Kalman filter finding the target's velocity, seed 002's
railway (bench track), and the scenario's [target] table."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from picker.bench.track import bench_track, track_run
from picker.cli import main
from picker.errors import ConfigError, PickerError
from picker.paths import data_path
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.law_kalman import ConstantVelocityKalman, KalmanLaw
from picker.visual_servo.scenario import Scenario, load_scenario
from picker.visual_servo.simulator import ServoSimulation, scenario_law
from picker.visual_servo.target_motion import TargetMotion

SQUARE = data_path("sim", "scenarios", "square.toml")
RAILWAY = data_path("sim", "scenarios", "railway.toml")
U = 0.02  # m/s, the target's constant velocity along world x
LAMBDA = 2.0


def _drifting(tmp_path: Path, law: str, ki: float = 1.0) -> Scenario:
    """square.toml started at its goal, the block sliding along world x at U, constant gain."""
    text = SQUARE.read_text()
    start = text.index("[start]")
    desired = text.index("[desired]")
    law_at = text.index("[law]")
    goal = text[desired:law_at].replace("[desired]", "[start]")
    text = text[:start] + goal + text[desired:]
    text = text.replace(
        "gain = { lambda0 = 4.0, lambda_inf = 0.8, slope0 = 30.0 }", f"gain = {LAMBDA}"
    )
    text = text.replace("max_steps = 500", "max_steps = 300")
    text += f"\n[target]\nvelocity = [{U}, 0.0, 0.0]\n"
    path = tmp_path / "drift.toml"
    path.write_text(text)
    return replace(load_scenario(path), law=law, ki=ki)


def _lag_px(sc: Scenario) -> float:
    run = track_run(sc, sc.law)
    assert run.kept
    return run.lag_px


# ---------------------------------------------------------------------------------------------
# smoke


def test_railway_scenario_is_seed_002s() -> None:
    sc = load_scenario(RAILWAY)
    assert sc.target.rate == -0.698 and sc.target.centre == (0.54, 0.0)
    centroid = sc.points_world.mean(axis=0)
    assert np.hypot(centroid[0] - 0.54, centroid[1]) == pytest.approx(0.44, abs=1e-6)
    assert np.allclose(sc.points_world[:, 2], 0.04)
    assert sc.target.speed(sc.points_world) == pytest.approx(0.44 * 0.698, rel=1e-6)
    assert sc.law == "pi" and sc.gain(0.0) == 5.165 and sc.ki == 1.5


def test_cli_bench_track_prints_the_figures(capsys) -> None:
    assert main(["bench", "track", "--law", "kalman", "--trials", "1"]) == 0
    r = json.loads(capsys.readouterr().out)
    for key in ("tracking_rms_px", "lag_px", "success_rate", "baseline_lag_px", "lag_ratio"):
        assert key in r
    assert r["law"] == "kalman" and r["speed_m_s"] == pytest.approx(0.3071, abs=1e-4)


# ---------------------------------------------------------------------------------------------
# correctness vs reference


def test_proportional_law_lags_by_ds_dt_over_lambda(tmp_path: Path) -> None:
    """Seed 004: a P law tracking a target at feature velocity ds/dt lags by (1/lambda) ds/dt:
    here f U / (Z lambda) pixels for each point (Z = 0.12 m, f = 683.23 px)."""
    lag = _lag_px(_drifting(tmp_path, "ibvs"))
    assert lag == pytest.approx(683.23 * U / (0.12 * LAMBDA), rel=0.03)


def test_integral_law_removes_a_constant_velocity_lag(tmp_path: Path) -> None:
    p_lag = _lag_px(_drifting(tmp_path, "ibvs"))
    pi_lag = _lag_px(_drifting(tmp_path, "pi", ki=LAMBDA**2 / 4))  # critically damped
    assert p_lag > 50 and pi_lag < 0.005 * p_lag


def test_integral_law_without_ki_is_the_proportional_law(tmp_path: Path) -> None:
    assert _lag_px(_drifting(tmp_path, "pi", ki=0.0)) == pytest.approx(
        _lag_px(_drifting(tmp_path, "ibvs")), rel=1e-9
    )


def test_kalman_filter_converges_to_a_known_velocity() -> None:
    rng = np.random.default_rng(1)
    w = np.array([0.8, -0.25, 0.0, 1.5])
    kf = ConstantVelocityKalman(4, dt=1 / 30, accel=1e-3, meas=1e-3)
    z_prev = np.zeros(4)
    for k in range(1, 451):  # 15 s of positions with 1e-3 noise
        z = w * k / 30 + rng.normal(0, 1e-3, 4)
        kf.update(z - z_prev)
        z_prev = z
    assert np.abs(kf.velocity - w).max() < 0.01


def test_kalman_law_estimates_the_targets_feature_velocity(tmp_path: Path) -> None:
    """Camera looking down with its y axis along world -x: the block's motion U along world x
    moves every point at dy/dt = -U / Z in the image, dx/dt = 0; the law's filter finds it
    from the feature motion minus the camera's own."""
    sc = _drifting(tmp_path, "kalman")
    law = scenario_law(sc)
    assert isinstance(law, KalmanLaw)
    ServoSimulation(sc, law).run()
    w = law.target_velocity
    assert w is not None
    want = np.tile([0.0, -U / 0.12], 4)
    assert np.abs(w - want).max() < 0.005 * U / 0.12


def test_kalman_law_lags_a_tenth_of_the_proportional_law_on_the_railway() -> None:
    r = bench_track("kalman", trials=1)
    assert r["baseline_lag_px"] > 100  # about f v / (Z lambda) = 135 px
    assert r["lag_px"] <= 0.1 * r["baseline_lag_px"] and r["success_rate"] == 1.0


def test_kalman_law_lag_free_on_a_drift(tmp_path: Path) -> None:
    assert _lag_px(_drifting(tmp_path, "kalman")) < 0.01 * _lag_px(_drifting(tmp_path, "ibvs"))


# ---------------------------------------------------------------------------------------------
# edge cases


def test_target_speed_rescales_the_path() -> None:
    sc = load_scenario(RAILWAY)
    m = sc.target.with_speed(0.1, sc.points_world)
    assert m.speed(sc.points_world) == pytest.approx(0.1)
    assert m.centre == sc.target.centre and m.rate < 0
    with pytest.raises(ValueError, match="stands still"):
        TargetMotion().with_speed(0.1, sc.points_world)


def test_bench_track_refuses_a_still_target() -> None:
    with pytest.raises(PickerError, match="square.toml: the target stands still"):
        bench_track("ibvs", scenario=SQUARE, trials=1)


@pytest.mark.parametrize(
    ("table", "key", "problem"),
    [
        ('[target]\nrate = "fast"\n', "target.rate", "number"),
        ("[target]\nvelocity = [0.1, 0.0]\n", "target.velocity", "[ux, uy, uz]"),
        ("[target]\nspin = 1.0\n", "target.spin", "unknown key"),
    ],
)
def test_bad_target_table_names_file_and_key(
    tmp_path: Path, table: str, key: str, problem: str
) -> None:
    bad = tmp_path / "t.toml"
    bad.write_text(SQUARE.read_text() + "\n" + table)
    with pytest.raises(ConfigError) as e:
        load_scenario(bad)
    assert "t.toml" in str(e.value) and key in str(e.value) and problem in str(e.value)


def test_a_still_scenario_still_stops_at_convergence() -> None:
    s = ServoSimulation(load_scenario(SQUARE)).run()
    assert s.converged and s.reason == "converged"


def test_a_tracked_targets_desired_pose_moves_with_it() -> None:
    """The summary's pose error is to the desired pose carried along by the target: the
    Kalman law on the noise-free railway ends on it."""
    sim = ServoSimulation(load_scenario(RAILWAY), "kalman")
    s = sim.run()
    assert s.reason == "max_steps" and s.converged
    assert s.translation_error < 1e-6 and s.rotation_error < 1e-6


def test_cli_servo_sim_tracks_the_railway(capsys) -> None:
    assert main(["servo", "sim", "--scenario", "scenarios/railway.toml", "--law", "kalman"]) == 0
    assert "tracked the moving target, within the stop threshold" in capsys.readouterr().out
    assert main(["servo", "sim", "--scenario", "scenarios/railway.toml", "--law", "ibvs"]) == 1


def test_cli_bench_track_on_a_still_scenario_is_a_one_line_error(capsys) -> None:
    code = main(["bench", "track", "--scenario", "scenarios/square.toml", "--trials", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "square.toml: the target stands still" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def _pi_after(actuation, steps: int = 50, **settings) -> np.ndarray:
    """The pi law's integral after ``steps`` cycles at a constant error (a stuck target)."""
    from picker.visual_servo.law_pi import PiLaw
    from picker.visual_servo.servo_law import LawSettings

    st = LawSettings(gain=2.0, ki=1.0, interaction="current", integral_on_below=1.0, **settings)
    law = PiLaw(st, actuation)
    xy_star = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    law.reset(PointFeatures(xy_star, np.ones(3)))
    for _ in range(steps):
        law.command(PointFeatures(xy_star + 0.05, np.ones(3)), np.zeros(0), np.zeros(6))
    assert law.integral is not None
    return law.integral


def test_pi_integrates_the_error_when_free() -> None:
    from picker.visual_servo.servo_law import CameraActuation

    np.testing.assert_allclose(_pi_after(CameraActuation(0.04)), 50 * 0.04 * 0.05)


def test_pi_anti_windup_no_integration_while_saturated() -> None:
    from picker.visual_servo.servo_law import CameraActuation

    # the first cycle integrates (no command was cut yet), none after: 1 of 50 steps
    np.testing.assert_allclose(_pi_after(CameraActuation(0.04, max_linear=1e-4)), 0.04 * 0.05)


def test_pi_anti_windup_bounds_the_integral_term() -> None:
    from picker.visual_servo.servo_law import CameraActuation

    integral = _pi_after(CameraActuation(0.04), integral_max=0.01)
    assert np.max(np.abs(1.0 * integral)) == pytest.approx(0.01)


def test_kalman_feeds_forward_only_a_significant_velocity() -> None:
    """On a still target the estimate is noise and nothing is fed forward (the arm's aligner
    timed out on 2 of 10 still blocks when it was); a real motion passes whole."""
    rng = np.random.default_rng(3)
    still = ConstantVelocityKalman(8, dt=1 / 30, accel=0.01, meas=1.5e-3)
    moving = ConstantVelocityKalman(8, dt=1 / 30, accel=0.01, meas=1.5e-3)
    fed = []
    for _ in range(300):
        noise = rng.normal(0, 1.5e-3, 8)
        still.update(noise)
        moving.update(np.full(8, 1.0 / 30) + noise)  # 1/s: ~680 px/s on the sim camera
        fed.append(np.abs(still.significant_velocity()).max() / still.velocity_sigma)
    assert np.mean(np.array(fed) == 0) > 0.5 and np.mean(fed) < 0.2
    np.testing.assert_array_equal(moving.significant_velocity(), moving.velocity)
