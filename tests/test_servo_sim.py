"""The free-flying camera simulator: shipped scenarios, convergence from several starts for
each interaction choice, what fails (L* at large rotations, L at 180 deg), scenario file
validation, and the ``picker servo sim`` command."""

from __future__ import annotations

import doctest
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import picker.visual_servo.simulator
from picker.cli import main
from picker.errors import ConfigError
from picker.geometry import exp_twist, inv_T, make_T, rot_z, transform_points
from picker.paths import data_path
from picker.visual_servo.scenario import load_scenario
from picker.visual_servo.simulator import FreeFlyingCamera, ServoSimulation

SCENARIOS = data_path("sim", "scenarios")
# still targets: they converge and stop (moving ones are tracked: tests/test_track.py)
SHIPPED = sorted(p.name for p in SCENARIOS.glob("*.toml") if not load_scenario(p).target.moving)


def _scenario(name: str):
    return load_scenario(SCENARIOS / name)


# ---------------------------------------------------------------------------------------------
# smoke


def test_simulator_docstring_example() -> None:
    result = doctest.testmod(picker.visual_servo.simulator)
    assert result.attempted > 0 and result.failed == 0


def test_free_flying_camera_uses_the_exact_exponential() -> None:
    """A constant twist held for 10 steps of dt lands where exp(10 dt v) puts it."""
    T0 = make_T(rot_z(0.4), [0.1, -0.2, 0.3])
    v = np.array([0.1, -0.05, 0.2, 0.3, -0.4, 0.9])
    cam = FreeFlyingCamera(T0)
    for _ in range(10):
        cam.apply(v, 0.05)
    np.testing.assert_allclose(cam.T_world_camera, T0 @ exp_twist(0.5 * v), atol=1e-12)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_converge(name: str) -> None:
    sc = _scenario(name)
    summary = ServoSimulation(sc).run()
    assert summary.converged, summary
    assert summary.reason == "converged"
    assert summary.error_norm <= sc.stop_error_norm
    assert 0 < summary.steps < sc.max_steps
    if sc.T_world_camera_desired is not None:  # reaching s* means reaching the pose
        assert summary.translation_error < 2e-4 and summary.rotation_error < 1e-3


def test_step_records_and_saturation() -> None:
    sc = replace(_scenario("square.toml"), max_linear=0.02, max_angular=0.2)
    steps = list(ServoSimulation(sc).steps())
    assert [s.step for s in steps] == list(range(len(steps)))
    np.testing.assert_allclose([s.t for s in steps], np.arange(len(steps)) * sc.dt)
    v = np.array([s.v for s in steps])
    assert np.abs(v[:, :3]).max() <= sc.max_linear + 1e-12
    assert np.abs(v[:, 3:]).max() <= sc.max_angular + 1e-12
    # Far from the goal a limit is hit exactly (ViSP's scaling, not clipping).
    ratio = np.maximum(np.abs(v[:, :3]).max(1) / sc.max_linear, np.abs(v[:, 3:]).max(1) / 0.2)
    assert ratio[0] == pytest.approx(1.0, abs=1e-12)
    assert ratio[-1] < 0.01
    # error_norm is the pixel error of the measured points.
    np.testing.assert_allclose(
        steps[0].error_norm, np.linalg.norm(steps[0].uv_px - sc.desired_px), rtol=1e-12
    )


# ---------------------------------------------------------------------------------------------
# correctness vs reference


def _random_starts(sc, n: int, seed: int) -> list[np.ndarray]:
    """Start poses around the desired one (offsets up to 4 cm, rotations up to ~45 deg) from
    which the camera sees every point at least 20 px inside the image."""
    rng = np.random.default_rng(seed)
    starts: list[np.ndarray] = []
    while len(starts) < n:
        xi = np.concatenate([rng.uniform(-0.04, 0.04, 3), rng.uniform(-0.45, 0.45, 3)])
        xi[2] = rng.uniform(-0.04, 0.02)  # not closer than 8 cm to the block
        T = sc.T_world_camera_desired @ exp_twist(xi)
        P_c = transform_points(inv_T(T), sc.points_world)
        if np.all(P_c[:, 2] > 0) and np.all(sc.camera.in_image(sc.camera.project(P_c), 20.0)):
            starts.append(T)
    return starts


@pytest.mark.parametrize("interaction", ["current", "desired", "mean", "mean_pinv"])
def test_converges_from_several_starts(interaction: str) -> None:
    """Every choice of L reaches s*, and so the desired pose, from random starts."""
    sc = replace(_scenario("square.toml"), interaction=interaction, max_steps=400)
    for T in _random_starts(sc, 5, seed=7):
        s = ServoSimulation(replace(sc, T_world_camera_start=T)).run()
        assert s.converged, (interaction, T, s)
        assert s.translation_error < 1e-4 and s.rotation_error < 1e-3


def _rotated_start(sc, degrees: float):
    D = sc.T_world_camera_desired
    return replace(
        sc,
        T_world_camera_start=D @ make_T(rot_z(math.radians(degrees)), [0, 0, 0]),
        max_steps=2000,
        max_linear=math.inf,
        max_angular=math.inf,
    )


def test_rotation_about_the_optical_axis_per_choice() -> None:
    """Seed 004's examples, as they come out here: at 90 deg all four choices converge; at
    160 deg the constant L* drives the camera into the plane (a point goes behind it) while
    L, mean and mean_pinv converge; at 179 deg L retreats without end (the rank drops at
    180 deg) while the mean still turns in place."""
    sc = _scenario("rotation_90.toml")
    outcomes = {}
    for deg in (90, 160, 179):
        for choice in ("current", "desired", "mean", "mean_pinv"):
            s = ServoSimulation(replace(_rotated_start(sc, deg), interaction=choice)).run()
            outcomes[deg, choice] = s
    for choice in ("current", "desired", "mean", "mean_pinv"):
        assert outcomes[90, choice].converged, choice
    assert not outcomes[160, "desired"].converged
    assert outcomes[160, "desired"].reason == "point_behind_camera"
    for choice in ("current", "mean", "mean_pinv"):
        assert outcomes[160, choice].converged, choice
    assert not outcomes[179, "current"].converged
    assert outcomes[179, "mean"].converged and outcomes[179, "mean_pinv"].converged
    # The mean turns in place: no translation at all on the way (symmetric square).
    assert outcomes[179, "mean"].translation_error < 1e-12


def test_current_L_retreats_along_the_optical_axis_at_90_degrees() -> None:
    """Chaumette's observation: with L(s, Z) the points go straight in the image, so the
    camera backs off while it turns; with the mean it stays put."""
    sc = _rotated_start(_scenario("rotation_90.toml"), 90)
    for choice, retreats in (("current", True), ("mean", False)):
        sim = ServoSimulation(replace(sc, interaction=choice))
        z = [(inv_T(sc.T_world_camera_desired) @ step.T_world_camera)[2, 3] for step in sim.steps()]
        assert sim.summary.converged
        assert bool(min(z) < -0.05) is retreats, (choice, min(z))


def test_wrong_desired_depth_only_shapes_the_path() -> None:
    """ViSP's servoSimuFourPoints2DCamVelocity tells the law Z* = 1 m for a target 10 m away;
    it still converges, to the pose that shows s*."""
    sc = _scenario("visp_four_points_mean.toml")
    assert np.allclose(sc.Z_desired, 1.0)
    s = ServoSimulation(sc).run()
    assert s.converged
    P_c = transform_points(inv_T(s.T_world_camera), sc.points_world)
    np.testing.assert_allclose(P_c[:, 2], 10.0, atol=1e-2)


# ---------------------------------------------------------------------------------------------
# edge cases: scenario files


_GOOD = """
[camera]
K = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]
image_size = [640, 480]

[scene]
points = [[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0]]

[start]
T_world_camera = [[1.0, 0.0, 0.0, 0.01], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.5],
                  [0.0, 0.0, 0.0, 1.0]]

[desired]
T_world_camera = [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.4],
                  [0.0, 0.0, 0.0, 1.0]]

[law]
interaction = "mean"
depth = "true"
gain = 1.0

[sim]
dt = 0.04
max_steps = 300

[stop]
error_norm = 0.01
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "case.toml"
    p.write_text(text)
    return p


def test_minimal_scenario_loads_and_runs(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path, _GOOD))
    assert sc.max_linear == math.inf and sc.max_angular == math.inf
    np.testing.assert_allclose(sc.Z_desired, 0.4)
    assert ServoSimulation(sc).run().converged


@pytest.mark.parametrize(
    ("old", "new", "key", "problem"),
    [
        (
            "K = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]",
            "K = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0]]",
            "camera.K",
            "3 x 3",
        ),
        (
            "K = [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]",
            "K = [[-600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]]",
            "camera.K",
            "focal",
        ),
        ("image_size = [640, 480]", "image_size = [640]", "camera.image_size", "width"),
        ("image_size = [640, 480]", "image_size = [640, 480]\ndist = [0.1]", "camera.dist", "k1"),
        ("[0.05, -0.05, 0.0]]", "[0.05, -0.05]]", "scene.points", "N x 3"),
        ("[0.0, 0.0, -1.0, 0.5]", "[0.0, 0.0, -1.0, -0.5]", "start.T_world_camera", "behind"),
        ("[1.0, 0.0, 0.0, 0.01]", "[2.0, 0.0, 0.0, 0.01]", "start.T_world_camera", "rotation"),
        ('interaction = "mean"', 'interaction = "median"', "law.interaction", "one of"),
        ('depth = "true"', 'depth = "fixed"', "law.Z", "missing"),
        ('depth = "true"', 'depth = "true"\nZ = 0.5', "law.Z", "fixed"),
        ("gain = 1.0", "gain = -1.0", "law.gain", "positive"),
        ("gain = 1.0", "gain = { lambda0 = 4.0, lambda_inf = 0.4 }", "law.gain.slope0", "missing"),
        (
            "gain = 1.0",
            "gain = { lambda0 = 4.0, lambda_inf = 0.4, slope = 1.0 }",
            "law.gain.slope",
            "unknown",
        ),
        ("gain = 1.0", 'gain = "fast"', "law.gain", "number"),
        ("dt = 0.04", "dt = 0", "sim.dt", "positive"),
        ("max_steps = 300", "max_steps = 2.5", "sim.max_steps", "integer"),
        ("max_steps = 300", "max_steps = 300\nmax_linear = 0", "sim.max_linear", "positive"),
        ("error_norm = 0.01", "error_nrom = 0.01", "stop.error_nrom", "unknown"),
        ("[stop]\nerror_norm = 0.01", "", "stop", "missing"),
    ],
)
def test_bad_scenario_names_file_and_key(
    tmp_path: Path, old: str, new: str, key: str, problem: str
) -> None:
    assert old in _GOOD
    path = _write(tmp_path, _GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    err = info.value
    assert err.key == key, str(err)
    assert problem in err.problem, str(err)
    assert str(path) in str(err) and key in str(err)


def test_desired_pixels_need_Z_star_when_the_law_uses_it(tmp_path: Path) -> None:
    text = _GOOD.replace(
        _GOOD[_GOOD.index("[desired]") : _GOOD.index("[law]")],
        "[desired]\npixels = [[395, 165], [245, 165], [245, 315], [395, 315]]\n\n",
    )
    with pytest.raises(ConfigError, match="desired.Z") as info:
        load_scenario(_write(tmp_path, text))
    assert info.value.key == "desired.Z"
    sc = load_scenario(_write(tmp_path, text.replace('"mean"', '"current"')))
    assert sc.Z_desired is None and sc.T_world_camera_desired is None
    sc = load_scenario(_write(tmp_path, text.replace("[desired]\n", "[desired]\nZ = 0.4\n")))
    np.testing.assert_allclose(sc.Z_desired, 0.4)
    assert ServoSimulation(sc).run().converged
    both = _GOOD.replace("[desired]\n", "[desired]\npixels = [[1, 2], [3, 4], [5, 6], [7, 8]]\n")
    with pytest.raises(ConfigError, match="exactly one") as info:
        load_scenario(_write(tmp_path, both))
    assert info.value.key == "desired"


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(_write(tmp_path, "[camera\n"))
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(tmp_path / "nope.toml")


# ---------------------------------------------------------------------------------------------
# the command


def test_cli_json_lines_and_summary(capsys) -> None:
    assert main(["servo", "sim", "--scenario", "scenarios/rotation_90.toml", "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    steps, summary = lines[:-1], lines[-1]
    assert len(steps) == summary["steps"] > 10
    for i, s in enumerate(steps):
        assert set(s) == {"step", "t", "v", "error_norm"}
        assert s["step"] == i and len(s["v"]) == 6
        assert all(isinstance(x, float) for x in s["v"])
    assert steps[0]["error_norm"] > 100 > 0.01 > summary["error_norm"]
    assert summary["converged"] is True and summary["reason"] == "converged"
    assert summary["translation_error"] < 1e-6


def test_cli_human_summary_and_exit_codes(tmp_path: Path, capsys) -> None:
    assert main(["servo", "sim", "--scenario", str(SCENARIOS / "square.toml")]) == 0
    out = capsys.readouterr().out
    assert "square.toml: converged after" in out and "error norm" in out
    short = _write(tmp_path, _GOOD.replace("max_steps = 300", "max_steps = 3"))
    assert main(["servo", "sim", "--scenario", str(short)]) == 1
    assert "did not converge (max_steps) after 3 steps" in capsys.readouterr().out
    bad = _write(tmp_path, _GOOD.replace("dt = 0.04", "dt = -1"))
    assert main(["servo", "sim", "--scenario", str(bad)]) == 2
    assert f"{bad}: sim.dt: must be positive" in capsys.readouterr().err
