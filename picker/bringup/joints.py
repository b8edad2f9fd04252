"""Bring-up step *joints*: each joint's zero offset and range, recorded hand-guided.

:func:`picker.calibration.joints.calibrate_joints` does the work (torque off, three prompts
per joint: its zero mark, one end, the other end); this step gives it an arm and a hand.
The gripper's closed and open ticks follow (:mod:`picker.bringup.gripper`).
On the real arm the hand is the person at the keyboard. On sim/HIL the script plays the
person: at each prompt it puts the joint where the truth says its mark and its hard stops
are (a horn mounted ``offset_ticks`` off reports its zero mark at drawn zero + offset), so
the step must recover the truth's offsets; the figure is the worst difference.

The simulated arm is built for this step with its travel limits opened to the encoder's
turn (a limp arm moved by hand goes to its hard stops, not to the drawn limits).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace

from picker.bringup.folder import Setup
from picker.bringup.gripper import calibrate_gripper, write_gripper
from picker.bringup.state import StepResult
from picker.calibration.joints import calibrate_joints, write_calibration
from picker.dynamixel.servo_map import ServoMap
from picker.sim.truth import Truth, servo_truths, true_servo_map

__all__ = ["MAX_OFFSET_ERROR_TICKS", "GuidedHand", "mark_ticks", "step_joints"]

#: The issue's target for recovered zero offsets [ticks].
MAX_OFFSET_ERROR_TICKS = 2
#: How long the person takes to move a joint to a mark and press Enter [s of rig time].
HAND_S = 4.0
#: How far past the drawn limits a joint without hard stops in the truth is moved [rad].
NO_STOP_BEYOND_RAD = 0.08


def mark_ticks(drawing: ServoMap, truth: Truth | None) -> dict[str, tuple[int, ...]]:
    """Where the person puts each joint, in ticks as its servo reports them: its zero
    mark and the two ends of its travel (the truth's hard stops); the gripper: closed
    (fingers touching) and fully open."""
    entries = servo_truths(truth, drawing) if truth is not None else {}
    out: dict[str, tuple[int, ...]] = {}
    for j in drawing.joints:
        e = entries.get(j.id)
        off = e.offset_ticks if e is not None else 0
        if e is not None and e.range_ticks is not None:
            lo, hi = e.range_ticks
        else:
            extra = round(NO_STOP_BEYOND_RAD / j.tick_rad)
            a, b = j.limit_ticks()
            lo, hi = (max(0, a - extra + off), min(j.resolution - 1, b + extra + off))
        out[j.name] = (j.zero_offset_ticks + off, lo, hi)
    g = drawing.gripper
    e = entries.get(g.id)
    off = e.offset_ticks if e is not None else 0
    out[g.name] = (g.closed_ticks + off, g.open_ticks + off)  # fingers touching, fully open
    return out


class GuidedHand:
    """Answers :func:`calibrate_joints`'s prompts by putting the named joint at its next
    mark (``place(servo_id, ticks)``), as the person would."""

    def __init__(
        self,
        servo_map: ServoMap,
        marks: dict[str, tuple[int, ...]],
        place: Callable[[int, int], None],
    ) -> None:
        self.ids = {j.name: j.id for j in servo_map.servos}
        self.gripper = servo_map.gripper.name
        self.marks, self.place = marks, place
        self.step: dict[str, int] = {}
        self.prompts: list[str] = []

    def __call__(self, text: str) -> None:
        self.prompts.append(text)
        m = re.search(r"joint '([^']+)'", text)
        if m is None and "gripper" not in text:
            raise RuntimeError(f"the guided hand cannot follow the prompt {text!r}")
        name = m.group(1) if m is not None else self.gripper
        k = self.step.get(name, 0)
        self.step[name] = k + 1
        self.place(self.ids[name], self.marks[name][k])


class _SimHandArm:
    """The simulated arm as joint calibration sees it: ticks through the drawn map."""

    def __init__(self, rig, servo_map: ServoMap, truth: Truth | None) -> None:
        self.rig, self.servo_map = rig, servo_map
        built = true_servo_map(truth, servo_map) if truth is not None else servo_map
        self.true_gripper = built.gripper

    def open(self) -> object:
        return self

    def disable(self) -> None:
        self.rig.arm.disable()

    def present_ticks(self) -> dict[int, int]:
        q = self.rig.arm.read_positions()
        out = {j.id: j.rad_to_ticks(v) for j, v in zip(self.servo_map.joints, q, strict=True)}
        g = self.servo_map.gripper
        out[g.id] = g.rad_to_ticks(self.rig.arm.status().servos[-1].position)
        return out

    def place(self, servo_id: int, ticks: int) -> None:
        if servo_id == self.true_gripper.id:  # the fingers, at the opening those ticks are
            self.rig.arm.guide_gripper(self.true_gripper.ticks_to_opening(ticks))
            return
        q = self.rig.arm.read_positions()
        i = [j.id for j in self.servo_map.joints].index(servo_id)
        q[i] = self.servo_map.joints[i].ticks_to_rad(ticks)
        self.rig.arm.set_state(q)  # the limp shaft, moved by hand (stops at its hard stop)


@contextmanager
def _guided_arm(setup: Setup, drawing: ServoMap, truth: Truth | None) -> Iterator[tuple]:
    """``(arm, place, clock)`` for hand-guiding on the setup's backend, closed after."""
    from picker.rigs.checks import rig_parts
    from picker.rigs.open import open_rig, open_sim_rig

    if setup.backend == "sim":
        limp = tuple(replace(j, limits_rad=(-2 * math.pi, 2 * math.pi)) for j in drawing.joints)
        parts = rig_parts("sim", setup.scene, setup.seed, arm=replace(drawing, joints=limp))
        with open_sim_rig(replace(parts, truth=truth)) as sim:
            hand_arm = _SimHandArm(sim, drawing, truth)
            yield hand_arm, hand_arm.place, sim.clock
    elif setup.backend == "hil":
        from picker.rigs.hil import HilRig

        parts = rig_parts("hil", setup.scene, setup.seed, arm=drawing)
        with open_rig(replace(parts, truth=truth)) as hil:
            assert isinstance(hil, HilRig)
            servos = hil.emulator.servos

            def place(servo_id: int, ticks: int) -> None:
                servos[servo_id].write("present_position", ticks)

            yield hil.arm, place, hil.clock
    else:  # the real arm: the person moves it (not testable without one)
        from picker.clock import WallClock
        from picker.hardware.arm import DynamixelArm

        real = DynamixelArm(drawing, port=setup.port)
        try:
            yield real, None, WallClock()
        finally:
            real.close()


def step_joints(setup: Setup, prompt: Callable[[str], object] | None = None) -> StepResult:
    """Record the zero offsets and ranges; write ``servo_map.toml`` into the folder.

    Args:
        prompt: the person's prompt on the real arm (default ``input``); sim/HIL: the
            guided hand.
    """
    drawing, truth = setup.drawing_map(), setup.truth()
    with _guided_arm(setup, drawing, truth) as (arm, place, clock):
        t0 = clock.now()
        hand = prompt or (
            input if place is None else GuidedHand(drawing, mark_ticks(drawing, truth), place)
        )
        results = calibrate_joints(arm, hand)
        closed, opened = calibrate_gripper(arm, hand, drawing)
        rig_s = clock.now() - t0 + HAND_S * (3 * len(results) + 2)
    write_calibration(drawing, results, setup.path("servo_map"))
    write_gripper(setup.path("servo_map"), drawing, closed, opened)
    found = {
        r.name: r.zero_offset_ticks - j.zero_offset_ticks
        for r, j in zip(results, drawing.joints, strict=True)
    }
    found[drawing.gripper.name] = closed - drawing.gripper.closed_ticks
    data: dict = {
        "offset_ticks": found,
        "limits_rad": {r.name: list(r.limits_rad) for r in results},
    }
    line = ", ".join(f"{k} {v:+d}" for k, v in found.items())
    if truth is None:
        return StepResult(
            "pass", f"zero offsets from the drawings [ticks]: {line}", "", data, rig_s
        )
    entries = servo_truths(truth, drawing)
    true = {s.name: entries[s.id].offset_ticks if s.id in entries else 0 for s in drawing.servos}
    err = {k: found[k] - true[k] for k in found}
    worst = max(err, key=lambda k: abs(err[k]))
    data.update(true_offset_ticks=true, error_ticks=err, error_ticks_max=abs(err[worst]))
    figure = (
        f"zero offsets {line} ticks; worst against the truth {worst} {err[worst]:+d} "
        f"(limit {MAX_OFFSET_ERROR_TICKS})"
    )
    if abs(err[worst]) <= MAX_OFFSET_ERROR_TICKS:
        return StepResult("pass", figure, "", data, rig_s)
    advice = f"joint {worst} was not at its zero mark when recorded: --redo joints"
    return StepResult("fail", figure, advice, data, rig_s)
