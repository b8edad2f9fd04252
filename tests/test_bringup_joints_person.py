"""Bring-up's *joints* step on the real arm's code path, with a person at the keyboard.

The backend is ``real``: the Dynamixel driver opens the emulated servo bus on a
pseudo-terminal, and the step asks through ``input`` (patched here to the person). The
person reads each prompt and turns the named limp shaft by hand to the mark it names:
the servo reads the drawn ticks of that mark plus its horn's offset (a horn mounted off
by a spline or two), which is what the step must recover. The person refuses to turn a
shaft that holds torque, as a real one cannot.

Not reached: a physical arm (the emulated bus answers as MX-28s do).
"""

from __future__ import annotations

import re

import pytest

from picker.bringup import new_setup
from picker.bringup.joints import mark_ticks, step_joints
from picker.dynamixel.servo_map import load_servo_map
from picker.paths import data_path, default_scene_path
from picker.sim.servo_bus import ServoBusEmulator
from picker.sim.truth import ServoTruth, Truth

pytestmark = pytest.mark.realtime

ARM4 = data_path("hardware", "arm4.toml")
OFFSETS = {"waist": 37, "shoulder": -52, "elbow": 118, "wrist_pitch": -9, "gripper": 14}


class Person:
    """Reads a prompt and does what it says: the joint (or the gripper) it names, to the
    next of its marks, by hand (the emulated shaft's present position set)."""

    def __init__(self, emu: ServoBusEmulator, marks: dict[str, tuple[int, ...]], ids) -> None:
        self.emu, self.marks, self.ids = emu, marks, ids
        self.prompts: list[str] = []
        self.done: dict[str, int] = {}

    def __call__(self, text: str = "") -> str:
        self.prompts.append(text)
        m = re.search(r"joint '([^']+)'", text)
        name = m.group(1) if m else "gripper" if "gripper" in text else None
        assert name is not None, f"a person could not follow {text!r}"
        assert "press Enter" in text, text
        servo = self.emu.servos[self.ids[name]]
        assert servo.read("torque_enable") == 0, f"{name} holds torque: it cannot be turned"
        k = self.done.get(name, 0)
        self.done[name] = k + 1
        servo.write("present_position", self.marks[name][k])
        return ""  # Enter


@pytest.fixture
def person_run(tmp_path, monkeypatch):
    drawing = load_servo_map(ARM4)
    truth = Truth("a worn arm", servos=tuple(ServoTruth(k, v) for k, v in OFFSETS.items()))
    ids = {s.name: s.id for s in drawing.servos}
    with ServoBusEmulator(drawing) as emu:
        emu.step(0.0)
        person = Person(emu, mark_ticks(drawing, truth), ids)
        monkeypatch.setattr("builtins.input", person)
        setup = new_setup(
            tmp_path / "rig", "real", truth=None, seed=0, scene=default_scene_path(),
            drawing=ARM4, detector=str(data_path("models", "blocks")), port=emu.port,
            camera="0", log=lambda line: None,
        )  # fmt: skip
        result = step_joints(setup)  # no prompt given: the real arm asks through input
        torque = {sid: s.read("torque_enable") for sid, s in emu.servos.items()}
    return setup, result, person, torque, drawing


def test_the_person_guided_step_recovers_each_horns_offset(person_run) -> None:
    setup, r, _, _, drawing = person_run
    assert r.passed, (r.figure, r.advice)
    assert r.data["offset_ticks"] == OFFSETS
    new = load_servo_map(setup.path("servo_map"))
    for j, d in zip(new.joints, drawing.joints, strict=True):
        assert j.zero_offset_ticks == d.zero_offset_ticks + OFFSETS[j.name], j.name
    g, d = new.gripper, drawing.gripper
    assert (g.closed_ticks, g.open_ticks) == (d.closed_ticks + 14, d.open_ticks + 14)


def test_the_person_is_asked_three_marks_a_joint_and_two_for_the_gripper(person_run) -> None:
    _, _, person, _, drawing = person_run
    assert person.done == {**{j.name: 3 for j in drawing.joints}, "gripper": 2}
    assert len(person.prompts) == 3 * len(drawing.joints) + 2
    first = person.prompts[0]
    assert "'waist'" in first and f"servo {drawing.joints[0].id}" in first  # names the ID


def test_the_arm_is_left_limp_after_hand_guiding(person_run) -> None:
    """Torque was off for every mark (the person checks it) and stays off: nothing can
    jump when the step ends; the next step enables it where it rests."""
    *_, torque, _ = person_run
    assert set(torque.values()) == {0}, torque
