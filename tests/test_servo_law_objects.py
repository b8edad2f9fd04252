"""Servo laws as objects: one protocol (reset, command), one registry the CLI, AlignConfig and
the scenario files read; every law's fixed point; the arm's aligner runs the new laws."""

from __future__ import annotations

import doctest
from pathlib import Path

import numpy as np
import pytest

import picker.visual_servo.law_broyden
import picker.visual_servo.law_kalman
import picker.visual_servo.law_pi
import picker.visual_servo.law_proportional
import picker.visual_servo.law_registry
import picker.visual_servo.servo_law
import picker.visual_servo.target_motion
from picker.bench.trials import align_config, run_trial
from picker.cli import build_parser
from picker.errors import ConfigError
from picker.kinematics import ArmModel
from picker.paths import data_path
from picker.poses import survey_configuration
from picker.visual_servo.align import AlignOutcome
from picker.visual_servo.features import PointFeatures
from picker.visual_servo.law_registry import LAW_NAMES, LAWS, make_law
from picker.visual_servo.scenario import load_scenario
from picker.visual_servo.servo_law import (
    CameraActuation,
    JointActuation,
    LawSettings,
    ServoLaw,
)

SQUARE = data_path("sim", "scenarios", "square.toml")
# s*: a 21 mm square 0.2 m ahead, in the project's corner order
XY_STAR = np.array([[0.0525, 0.0525], [-0.0525, 0.0525], [-0.0525, -0.0525], [0.0525, -0.0525]])
Z_STAR = np.full(4, 0.2)


@pytest.fixture(scope="module")
def arm4() -> ArmModel:
    joints = ["waist", "shoulder", "elbow", "wrist_pitch"]
    return ArmModel(data_path("hardware", "arm4.urdf"), joints)


def _settings() -> LawSettings:
    return LawSettings(gain=2.0, interaction="mean", square_side=0.021, integral_on_below=1.0)


def _actuations(arm: ArmModel) -> dict[str, tuple[object, np.ndarray]]:
    """Each actuation with a q to command it at."""
    q = survey_configuration(arm)
    return {
        "camera": (CameraActuation(0.04, 0.1, 1.0), np.zeros(0)),
        "joints": (JointActuation(arm, np.full(arm.nq, 1.0), 1 / 30), q),
    }


# ---------------------------------------------------------------------------------------------
# smoke


@pytest.mark.parametrize(
    "module",
    [
        picker.visual_servo.servo_law,
        picker.visual_servo.law_proportional,
        picker.visual_servo.law_pi,
        picker.visual_servo.law_kalman,
        picker.visual_servo.law_broyden,
        picker.visual_servo.law_registry,
        picker.visual_servo.target_motion,
    ],
)
def test_docstring_examples(module) -> None:
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.parametrize("name", LAW_NAMES)
def test_every_law_is_a_servo_law_on_both_actuations(name: str, arm4: ArmModel) -> None:
    for actuation, _ in _actuations(arm4).values():
        law = make_law(name, _settings(), actuation)  # type: ignore[arg-type]
        assert isinstance(law, ServoLaw) and law.name == name


# ---------------------------------------------------------------------------------------------
# correctness vs reference


@pytest.mark.parametrize("name", LAW_NAMES)
@pytest.mark.parametrize("where", ["camera", "joints"])
def test_every_law_holds_still_at_s_star(name: str, where: str, arm4: ArmModel) -> None:
    """The fixed point: at s = s* every law commands zero, cycle after cycle (the integral
    and the filter have nothing to add)."""
    actuation, q = _actuations(arm4)[where]
    law = make_law(name, _settings(), actuation)  # type: ignore[arg-type]
    star = PointFeatures(XY_STAR, Z_STAR)
    law.reset(star)
    v = np.zeros(6 if where == "camera" else arm4.nq)
    for _ in range(5):
        v = law.command(star, q, v)
        assert np.abs(v).max() <= 1e-12, (name, where, v)


@pytest.mark.parametrize("name", LAW_NAMES)
def test_every_law_moves_towards_s_star(name: str) -> None:
    """Off s*, the first command reduces the error to first order: e . (L v) < 0."""
    from picker.visual_servo.interaction import interaction_matrix

    law = make_law(name, _settings(), CameraActuation(0.04))
    law.reset(PointFeatures(XY_STAR, Z_STAR))
    xy = XY_STAR + [0.01, -0.005]
    v = law.command(PointFeatures(xy, Z_STAR), np.zeros(0), np.zeros(6))
    e = (xy - XY_STAR).reshape(-1)
    assert e @ (interaction_matrix(xy, Z_STAR) @ v) < 0


def test_ibvs_law_is_the_ibvs_twist_then_saturation() -> None:
    """The object reproduces the function it wraps, bit for bit (default behaviour kept)."""
    from picker.visual_servo.interaction import estimate_interaction
    from picker.visual_servo.laws import ibvs_twist, saturate_twist

    law = make_law("ibvs", _settings(), CameraActuation(0.04, 0.01, 1.0))
    law.reset(PointFeatures(XY_STAR, Z_STAR))
    xy = XY_STAR * 1.3 + 0.02
    Z = np.full(4, 0.15)
    L = estimate_interaction("mean", xy, Z, XY_STAR, Z_STAR)
    want = saturate_twist(ibvs_twist(L, (xy - XY_STAR).reshape(-1), 2.0), 0.01, 1.0)
    got = law.command(PointFeatures(xy, Z), np.zeros(0), np.zeros(6))
    assert np.array_equal(got, want)


@pytest.mark.parametrize("name", ["pi", "kalman"])
def test_the_arms_aligner_runs_the_tracking_laws(name: str) -> None:
    """On a still block both new laws align the arm as IBVS does (within 0.5 px)."""
    tr = run_trial(3, config=align_config(law=name))
    assert tr.result.outcome is AlignOutcome.ALIGNED, tr.result.reason
    assert tr.true_final_rms_px <= 0.5


def test_the_kalman_law_aligns_a_still_block_with_noisy_pixels() -> None:
    """Bench align's seed 2 on arm4 (0.3 px noise, perturbed models): the Kalman law timed out
    when it fed its noise-only estimate forward; gated to significant motion it aligns."""
    from picker.bench.trials import BENCH_PERTURBATION

    tr = run_trial(
        2, config=align_config(law="kalman"), noise_px=0.3, perturbation=BENCH_PERTURBATION,
        start_jitter=0.08,
    )  # fmt: skip
    assert tr.result.outcome is AlignOutcome.ALIGNED, tr.result.reason
    assert tr.true_final_rms_px <= 0.5


class _Recording:
    """A law that counts its resets (and otherwise is the one it wraps)."""

    name = "recording"

    def __init__(self, inner: ServoLaw) -> None:
        self.inner, self.resets = inner, 0

    def reset(self, s_star: PointFeatures) -> None:
        self.resets += 1
        self.inner.reset(s_star)

    def command(self, *args, **kwargs) -> np.ndarray:
        return self.inner.command(*args, **kwargs)


def test_the_aligner_resets_its_law_on_a_new_goal_and_after_the_fine_phase() -> None:
    """The law's state (an integral, a filter) belongs to one s* and one stretch of servoing:
    the aligner resets it when it starts, and when a knock ends the fine phase (the features
    moved while the law was not looking)."""
    from picker.rigs.sim import make_rig
    from picker.visual_servo.align import Aligner
    from picker.visual_servo.features import normalized_from_pixels

    rig = make_rig(seed=3)
    aligner = Aligner.from_rig(rig, align_config(rig.scene, law="kalman"))
    law = _Recording(aligner.law)
    aligner.law = law
    assert aligner.start(rig.camera.read()) is None
    lp = aligner._loop
    assert lp is not None
    meas = lp.square.corners_px
    xy = normalized_from_pixels(aligner.camera_model, meas)
    q = rig.arm.read_positions()
    aligner._command(lp, xy, meas, 30.0, q, still=False)
    aligner._command(lp, xy, meas, 30.0, q, still=False)
    assert law.resets == 1  # one goal, servoing on
    lp.fine, lp.replanned = True, True
    aligner._command(lp, xy, meas, 30.0, q, still=False)  # knocked off (30 px > fine_exit)
    assert not lp.fine and law.resets == 2


# ---------------------------------------------------------------------------------------------
# edge cases


def _law_choices(*words: str) -> tuple[str, ...]:
    parser = build_parser()
    for w in words:
        sub = next(a for a in parser._actions if a.dest in ("command", "bench") or a.choices)
        parser = sub.choices[w]  # type: ignore[index]
    law = next(a for a in parser._actions if a.dest == "law")
    return tuple(law.choices)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "command", [("servo", "align"), ("servo", "sim"), ("bench", "align"), ("bench", "track")]
)
def test_the_cli_offers_the_registry(command: tuple[str, ...]) -> None:
    assert _law_choices(*command) == LAW_NAMES == tuple(LAWS)
    assert LAW_NAMES == ("ibvs", "pbvs", "pi", "kalman", "broyden")


def test_scenario_files_and_align_config_read_the_registry() -> None:
    from picker.visual_servo.align_result import LAWS
    from picker.visual_servo.scenario import SCENARIO_SCHEMA

    assert SCENARIO_SCHEMA.fields["law"].fields["name"].choices == LAW_NAMES  # type: ignore[attr-defined]
    assert LAWS == LAW_NAMES
    for name in LAW_NAMES:
        assert align_config(law=name).law == name


def test_the_simulator_runs_the_scenarios_law_unless_told_another() -> None:
    from picker.visual_servo.simulator import ServoSimulation

    railway = load_scenario(data_path("sim", "scenarios", "railway.toml"))
    assert ServoSimulation(railway).law.name == "pi"
    assert ServoSimulation(railway, "kalman").law.name == "kalman"
    assert ServoSimulation(load_scenario(SQUARE)).law.name == "ibvs"  # the default


def test_a_bad_law_name_in_align_config_names_the_field_and_value() -> None:
    with pytest.raises(ValueError, match=r"AlignConfig\.law: unknown alignment law 'pid'; "):
        align_config(law="pid")


def test_a_bad_law_name_in_a_scenario_names_file_field_and_value(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(
        SQUARE.read_text().replace('interaction = "mean"', 'name = "pid"\ninteraction = "mean"')
    )
    with pytest.raises(ConfigError) as e:
        load_scenario(bad)
    msg = str(e.value)
    assert "bad.toml" in msg and "law.name" in msg and "'pid'" in msg and "kalman" in msg


def test_pbvs_needs_a_square_scene(tmp_path: Path) -> None:
    bad = tmp_path / "five.toml"
    text = SQUARE.read_text().replace('interaction = "mean"', 'name = "pbvs"\ninteraction = "mean"')
    bad.write_text(
        text.replace(
            "  [0.2105, -0.0105, 0.0],\n]", "  [0.2105, -0.0105, 0.0],\n  [0.2, 0.0, 0.0],\n]"
        )
    )
    with pytest.raises(
        ConfigError, match=r"five\.toml.*law\.name.*'pbvs' needs a scene of 4 points"
    ):
        load_scenario(bad)


def test_pbvs_without_a_square_side_is_refused() -> None:
    with pytest.raises(ValueError, match="square_side"):
        make_law("pbvs", LawSettings(), CameraActuation(0.04))


def test_command_before_reset_is_an_error() -> None:
    for name in LAW_NAMES:
        law = make_law(name, _settings(), CameraActuation(0.04))
        with pytest.raises(RuntimeError, match="before reset"):
            law.command(PointFeatures(XY_STAR, Z_STAR), np.zeros(0), np.zeros(6))


def test_cli_pbvs_on_a_scene_that_is_no_square_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    from picker.cli import main

    five = tmp_path / "five.toml"
    text = SQUARE.read_text()
    five.write_text(
        text.replace(
            "  [0.2105, -0.0105, 0.0],\n]", "  [0.2105, -0.0105, 0.0],\n  [0.2, 0.0, 0.0],\n]"
        )
    )
    assert main(["servo", "sim", "--scenario", str(five), "--law", "pbvs"]) == 2
    err = capsys.readouterr().err.strip()
    assert "five.toml: law 'pbvs'" in err and "square_side" in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
