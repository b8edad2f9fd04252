"""Guided bring-up: from a new arm and camera to a rig folder with a verified first pick.

Steps, in order (:data:`~picker.bringup.runner.STEPS`), each a plain function of the
:class:`~picker.bringup.folder.Setup` returning a :class:`~picker.bringup.state.StepResult`
(pass/fail, a figure, one line of advice on failure):

1. ``port-and-bus`` (:mod:`.bus`): every servo of the map answers, with its model;
2. ``joints`` (:mod:`.joints`): zero offsets and ranges, hand-guided;
3. ``intrinsics`` (:mod:`.intrinsics`): the lens, from the board lying on the table;
4. ``hand-eye`` (:mod:`.hand_eye`): the camera mount, from generated poses over it;
5. ``verify`` (:mod:`.verify`): reprojection on unused poses, then one block sorted.

:func:`bring_up` runs them into a folder (:mod:`.folder`), resumable (:mod:`.runner`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from picker.bringup.folder import Setup, write_rig_file
from picker.bringup.runner import STEPS, open_state, run_steps, steps_to_run
from picker.bringup.state import STATE_FILE, BringupError, BringupState, StepResult

__all__ = [
    "STEPS",
    "BringupError",
    "BringupState",
    "StepResult",
    "bring_up",
    "new_setup",
    "step_bus",
]


def step_bus(setup: Setup) -> StepResult:
    """Port and bus: the real arm's port scanned; sim/HIL: the emulated bus of the map."""
    from picker.bringup.bus import check_bus

    sm = setup.drawing_map()
    if setup.backend == "real":
        return check_bus(str(setup.port), sm)
    from picker.sim.servo_bus import ServoBusEmulator

    with ServoBusEmulator(sm) as emu:
        return check_bus(emu.port, sm)


def new_setup(
    folder: Path,
    backend: str,
    *,
    truth: str | None,
    seed: int,
    scene: Path,
    drawing: Path,
    detector: str,
    port: str | None = None,
    camera: str | None = None,
    log: Callable[[str], None] = print,
) -> Setup:
    """A new bring-up's folder: made, its truth written (sim/HIL), a first rig file.

    Args:
        truth: a truth file or ``random`` (drawn from ``seed``), copied into the folder as
            ``truth.toml``; None: the simulated hardware is the drawings.

    Raises:
        ConfigError: a bad truth, scene or servo map (nothing written).
    """
    from picker.rigs.sim import rig_truth
    from picker.sim.scene import load_scene
    from picker.sim.truth import save_truth

    if truth is not None and backend == "real":
        raise BringupError("--truth is for --sim or --hil: the real arm is its own truth")
    drawn = rig_truth(truth, load_scene(scene), _map(drawing), seed) if truth else None
    folder.mkdir(parents=True, exist_ok=True)
    setup = Setup(
        folder, backend, drawing, scene, seed, detector, port, camera, drawn is not None, log
    )
    if drawn is not None:
        save_truth(drawn, setup.path("truth"))
    write_rig_file(setup, [])
    return setup


def _map(path: Path):
    from picker.dynamixel.servo_map import load_servo_map

    return load_servo_map(path)


def bring_up(
    setup_or_folder: Setup | Path,
    *,
    resume: bool = False,
    redo: str | None = None,
    start: str | None = None,
    pick: bool = True,
    log: Callable[[str], None] = print,
    steps: dict | None = None,
    ask: Callable[[str], object] | None = None,
) -> tuple[BringupState, bool]:
    """Run the bring-up (a new :func:`new_setup`, or a folder that holds one).

    Args:
        pick: verify ends with a first pick (the benchmark and tests may leave it out).
        steps: replace step functions by name (tests: an interruption).
        ask: a folder's run on the real arm: how the person is asked (``Setup.ask``).

    Returns:
        (the state, True when every step run passed).
    """
    if isinstance(setup_or_folder, Setup):
        setup = setup_or_folder
        state = BringupState(setup.folder / STATE_FILE, setup.to_json())
        state.save()
        names = list(STEPS)
    else:
        folder = setup_or_folder
        loaded = open_state(folder, resume, redo, start)
        if loaded is None:
            raise BringupError(f"{folder} holds no bring-up ({STATE_FILE})")
        state = loaded
        setup = Setup.from_json(folder, state.setup, log)
        setup.ask = ask
        names = steps_to_run(state, resume, redo, start)
    from picker.bringup.hand_eye import step_hand_eye
    from picker.bringup.intrinsics import step_intrinsics
    from picker.bringup.joints import step_joints
    from picker.bringup.verify import step_verify

    fns = {
        "port-and-bus": step_bus, "joints": step_joints, "intrinsics": step_intrinsics,
        "hand-eye": step_hand_eye,
        "verify": lambda s: step_verify(s, state.steps["hand-eye"].data, pick=pick),
    }  # fmt: skip
    fns.update(steps or {})
    if not names:
        setup.say("every step has passed: nothing to resume (--redo STEP or --from STEP)")
        return state, True
    return state, run_steps(setup, state, names, fns)
