"""``picker bringup``: the bus step names a missing servo, the joints step recovers a worn
arm's offsets (sim and HIL), the brought-up rig file keeps the simulated hardware the same
arm, an interrupted bring-up resumes where it stopped, and bad folders or state files are
refused with one line naming them.

The camera steps (intrinsics, hand-eye, verify) are in ``test_bringup_sim.py``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from picker.bringup import STEPS, BringupError, StepResult, bring_up, new_setup
from picker.bringup.bus import check_bus
from picker.bringup.joints import step_joints
from picker.bringup.state import load_state
from picker.cli import main
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import ConfigError
from picker.paths import data_path, default_scene_path
from picker.rigs.open import open_rig
from picker.sim.servo_bus import ServoBusEmulator
from picker.sim.servo_bus.roster import bus_servos
from picker.sim.truth import load_truth

WORN = data_path("sim", "truths", "worn_arm.toml")
ARM4 = data_path("hardware", "arm4.toml")
#: worn_arm.toml's horn offsets [ticks]
WORN_OFFSETS = {"waist": 37, "shoulder": -64, "elbow": 88, "wrist_pitch": -25}


def _setup(tmp_path, backend="sim", truth=WORN):
    return new_setup(
        tmp_path / "rig", backend, truth=None if truth is None else str(truth), seed=1,
        scene=default_scene_path(), drawing=ARM4, detector="truth", log=lambda line: None,
    )  # fmt: skip


def _bus_without(ids: set[int]) -> ServoBusEmulator:
    servos, _ = bus_servos(load_servo_map(ARM4), None, None)
    return ServoBusEmulator([s for s in servos if s.id not in ids])


@pytest.mark.realtime
def test_bus_step_names_a_missing_servo_and_the_chain_after_it() -> None:
    sm = load_servo_map(ARM4)
    elbow = next(j for j in sm.joints if j.name == "elbow")
    with _bus_without({elbow.id}) as emu:
        r = check_bus(emu.port, sm)
    assert r.status == "fail" and r.data["missing"] == [elbow.id]
    assert f"servo {elbow.id} (elbow)" in r.advice and "4/5" in r.figure
    tail = {s.id for s in sm.servos[3:]}  # wrist_pitch and gripper: the end of the chain
    with _bus_without(tail) as emu:
        r = check_bus(emu.port, sm)
    assert sorted(r.data["missing"]) == sorted(tail)
    assert "daisy-chain cable between elbow and wrist_pitch" in r.advice
    with _bus_without(set()) as emu:
        r = check_bus(emu.port, sm)
    assert r.passed and r.advice == "" and "5/5" in r.figure


def test_joints_step_recovers_the_worn_arms_offsets_on_sim(tmp_path) -> None:
    setup = _setup(tmp_path)
    r = step_joints(setup)
    assert r.passed, r.advice
    assert r.data["offset_ticks"] == {**WORN_OFFSETS, "gripper": 12}
    assert r.data["error_ticks_max"] == 0
    new, drawn = load_servo_map(setup.path("servo_map")), load_servo_map(ARM4)
    for j, d in zip(new.joints, drawn.joints, strict=True):
        assert j.zero_offset_ticks == d.zero_offset_ticks + WORN_OFFSETS[j.name]
    g, d = new.gripper, drawn.gripper
    assert (g.closed_ticks, g.open_ticks) == (d.closed_ticks + 12, d.open_ticks + 12)


def test_brought_up_servo_map_reads_true_angles_on_the_same_hardware(tmp_path) -> None:
    """The rig file names the calibrated map and the drawing: the simulated servos keep
    their horns (the truth is of the drawing), and the controller now reads true angles;
    with the nominal map it reads them off by the offsets."""
    from picker.bringup.folder import write_rig_file
    from picker.rigs.spec import load_rig_spec

    setup = _setup(tmp_path)
    assert step_joints(setup).passed
    write_rig_file(setup, ["port-and-bus", "joints"])
    spec = load_rig_spec(setup.path("rig"))
    assert spec.servo_map == setup.path("servo_map") and spec.drawing == ARM4
    with open_rig(spec, 1) as rig:
        err = rig.arm.read_positions() - rig.arm.q_true
        rig.arm.set_gripper(0.02)
        rig.arm.move_to(rig.q_home)
        rig.clock.sleep(1.0)
        grip = rig.arm.read_gripper().opening - rig.arm.opening
    tick = 2 * np.pi / 4096
    assert np.all(np.abs(err) <= tick), err
    assert abs(grip) < 1e-4 and abs(rig.arm.opening - 0.02) < 1e-3, grip
    nominal = load_rig_spec(setup.path("rig"))
    from dataclasses import replace

    with open_rig(replace(nominal, servo_map=ARM4, drawing=None), 1) as rig:
        off = (rig.arm.read_positions() - rig.arm.q_true) / tick
    sm = load_servo_map(ARM4)
    want = [j.direction * WORN_OFFSETS[j.name] for j in sm.joints]
    assert np.allclose(off, want, atol=1.0), off


@pytest.mark.realtime
def test_bus_and_joints_steps_on_the_hil_rig(tmp_path) -> None:
    setup = _setup(tmp_path, "hil")
    stop = StepResult("fail", "stopped here", "test")
    state, ok = bring_up(setup, steps={"intrinsics": lambda s: stop})
    assert not ok
    assert state.steps["port-and-bus"].passed and state.steps["joints"].passed
    assert state.steps["joints"].data["offset_ticks"] == {**WORN_OFFSETS, "gripper": 12}
    assert "intrinsics" in state.steps and "hand-eye" not in state.steps


def _stubs(calls: list[str], fail: dict | None = None) -> dict:
    def make(name):
        def step(setup):
            calls.append(name)
            if fail and name in fail:
                raise fail[name]
            return StepResult("pass", f"{name} ok")

        return step

    return {n: make(n) for n in STEPS}


def test_an_interrupted_bringup_resumes_at_the_step_it_was_in(tmp_path) -> None:
    setup = _setup(tmp_path, truth=None)
    calls: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        bring_up(setup, steps=_stubs(calls, {"intrinsics": KeyboardInterrupt()}))
    assert calls == ["port-and-bus", "joints", "intrinsics"]
    state = load_state(setup.folder / "bringup.json", STEPS)
    assert state.steps["intrinsics"].status == "running"
    assert state.passed("joints") and "hand-eye" not in state.steps
    calls.clear()
    state, ok = bring_up(setup.folder, resume=True, steps=_stubs(calls))
    assert ok and calls == ["intrinsics", "hand-eye", "verify"]
    calls.clear()
    bring_up(setup.folder, start="hand-eye", steps=_stubs(calls))
    assert calls == ["hand-eye", "verify"]
    calls.clear()
    state, _ = bring_up(setup.folder, redo="joints", steps=_stubs(calls))
    assert calls == ["joints"]  # the later steps were made from the old joints: dropped
    assert list(state.steps) == ["port-and-bus", "joints"]
    calls.clear()
    bring_up(setup.folder, resume=True, steps=_stubs(calls))
    assert calls == ["intrinsics", "hand-eye", "verify"]
    rig = (setup.folder / "rig.toml").read_text()
    assert "steps passed: port-and-bus, joints, intrinsics, hand-eye, verify" in rig


def test_a_folder_with_a_bringup_is_not_started_over(tmp_path, capsys) -> None:
    setup = _setup(tmp_path, truth=None)
    bring_up(setup, steps=_stubs([]))
    out = str(setup.folder)
    assert main(["bringup", "--sim", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "already holds a bring-up" in err and "--resume" in err
    assert main(["bringup", "--resume", "--out", str(tmp_path / "new")]) == 2
    assert "holds no bring-up" in capsys.readouterr().err
    assert main(["bringup", "--redo", "jionts", "--out", out]) == 2
    assert "did you mean 'joints'" in capsys.readouterr().err
    hand = tmp_path / "hand"
    hand.mkdir()
    (hand / "rig.toml").write_text('backend = "sim"\n')
    assert main(["bringup", "--sim", "--out", str(hand)]) == 2
    assert "no bring-up wrote" in capsys.readouterr().err
    assert (hand / "rig.toml").read_text() == 'backend = "sim"\n'
    (tmp_path / "file").write_text("x")
    assert main(["bringup", "--sim", "--out", str(tmp_path / "file")]) == 2
    assert "is a file" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("{not json", "not JSON"),
        ('{"version": 1, "setup": {}, "steps": {"jionts": {"status": "pass"}}}', "steps.jionts"),
        ('{"version": 1, "setup": {}, "steps": {"joints": {"status": "done"}}}', "status"),
        ('{"version": 7, "setup": {}, "steps": {}}', "version"),
    ],
)
def test_a_bad_state_file_is_named(tmp_path, capsys, text, key) -> None:
    folder = tmp_path / "rig"
    folder.mkdir()
    (folder / "bringup.json").write_text(text)
    with pytest.raises(ConfigError) as e:
        load_state(folder / "bringup.json", STEPS)
    assert "bringup.json" in str(e.value) and key in str(e.value)
    assert main(["bringup", "--resume", "--out", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bringup.json" in err and "Traceback" not in err


def test_a_state_file_naming_a_lost_file_is_refused(tmp_path) -> None:
    setup = _setup(tmp_path)
    bring_up(setup, steps=_stubs([]))
    (setup.folder / "truth.toml").unlink()
    with pytest.raises(BringupError, match="truth.toml: no such file"):
        bring_up(setup.folder, resume=True, steps=_stubs([]))


def test_truth_random_is_drawn_into_the_folder(tmp_path) -> None:
    setup = new_setup(
        tmp_path / "r", "sim", truth="random", seed=5, scene=default_scene_path(),
        drawing=ARM4, detector="truth", log=lambda line: None,
    )  # fmt: skip
    t = load_truth(setup.path("truth"))
    assert len(t.servos) == 5 and any(s.offset_ticks for s in t.servos)
    doc = json.loads(json.dumps(setup.to_json()))
    assert doc["truth"] == "truth.toml" and doc["backend"] == "sim"


def test_cli_prints_each_step_against_its_threshold(tmp_path, capsys, monkeypatch) -> None:
    """The command's summary and exit code, the steps replaced by quick ones (the real
    steps are tested above and in test_bringup_sim.py)."""
    import picker.bringup as bu
    from picker.bringup import hand_eye, intrinsics, joints, verify

    ok = StepResult("pass", "figure vs limit")
    monkeypatch.setattr(bu, "step_bus", lambda s: ok)
    monkeypatch.setattr(joints, "step_joints", lambda s: ok)
    monkeypatch.setattr(intrinsics, "step_intrinsics", lambda s: ok)
    monkeypatch.setattr(hand_eye, "step_hand_eye", lambda s: StepResult("fail", "1.9 mm", "add"))
    monkeypatch.setattr(verify, "step_verify", lambda s, d, pick=True: ok)
    out = tmp_path / "rig"
    args = ["bringup", "--sim", "--truth", str(WORN), "--out", str(out), "--quiet"]
    assert main(args) == 1
    text = capsys.readouterr().out
    assert "PASS joints        figure vs limit" in text
    assert "FAIL hand-eye      1.9 mm" in text and "advice: add" in text
    assert (out / "truth.toml").is_file() and (out / "rig.toml").is_file()
    monkeypatch.setattr(hand_eye, "step_hand_eye", lambda s: ok)
    assert main(["bringup", "--resume", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert doc["ok"] and list(doc["steps"]) == list(STEPS)
