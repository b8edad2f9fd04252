"""``open_rig``: the one way the commands build a rig (sim, HIL or real) from a rig spec.

The backends' own builders (:func:`picker.rigs.sim.make_rig`,
:func:`picker.rigs.hil.make_hil_rig`, :func:`picker.rigs.real.make_real_rig`) stay: this
calls them with what :func:`picker.rigs.checks.check_rig` read, so every file is checked
before a port or camera opens. A tool that needs a rig no file describes (a benchmark's
perturbed beliefs or drawn scene, bring-up's limp arm) changes the parts
:func:`picker.rigs.checks.rig_parts` gives and opens those: nothing else calls a builder.
"""

from __future__ import annotations

from collections.abc import Callable

from picker.errors import PickerError
from picker.interfaces import Camera, Rig
from picker.rigs.checks import CheckedRig, check_rig
from picker.rigs.sim import SimRig
from picker.rigs.spec import RigSpec, entry_error

__all__ = ["open_rig", "open_sim_rig"]


def open_rig(
    rig: RigSpec | CheckedRig,
    seed: int = 0,
    *,
    open_camera: Callable[[str], Camera] | None = None,
) -> Rig:
    """Build and open the rig ``rig`` describes: the simulated arm, the HIL rig (its
    emulated bus started) or the real arm (its camera opened, then the driver's safe
    start: every servo pinged and its model checked before torque comes on).

    Hold the result in a ``with`` (or :func:`picker.task.launch.run_task`): closing it
    stops the arm as the servo map's ``on_stop`` says.

    Args:
        rig: a spec (checked here first) or what :func:`check_rig` returned for it.
        seed: the simulated world's seed (and a ``random`` truth's); ignored for a
            :class:`CheckedRig`, which has its own.
        open_camera: the real arm: opens the camera from its ``camera.device`` (default
            :class:`~picker.hardware.opencv_camera.OpenCVCamera`; tests: a mock USB camera).

    Raises:
        ConfigError: a file is missing, malformed, mismatched or stale (nothing opened).
        PickerError: the real arm does not answer as its servo map says (nothing moved;
            with a rig file, the message names it).
    """
    checked = rig if isinstance(rig, CheckedRig) else check_rig(rig, seed)
    spec = checked.spec
    if spec.backend == "real":
        return _open_real(checked, open_camera)
    if spec.backend == "hil":
        from picker.rigs.hil import make_hil_rig

        return make_hil_rig(
            checked.scene, checked.seed, arm=checked.servo_map, belief_model=checked.model,
            belief_camera=checked.camera_model, truth=checked.truth,
        )  # fmt: skip
    from picker.rigs.sim import make_rig

    return make_rig(
        checked.scene, checked.seed, arm=checked.servo_map, belief_model=checked.model,
        belief_camera=checked.camera_model, truth=checked.truth,
    )  # fmt: skip


def open_sim_rig(rig: RigSpec | CheckedRig, seed: int = 0) -> SimRig:
    """:func:`open_rig` for a tool that runs on the simulator only (it needs the world and
    the renderer's truth): ``rig`` must be a sim rig.

    Raises:
        ConfigError: as :func:`open_rig`; or the spec is not a sim rig (naming it).
    """
    spec = rig.spec if isinstance(rig, CheckedRig) else rig
    if spec.backend != "sim":
        raise entry_error(spec, "backend", f"{spec.backend}: this runs on the simulator only")
    rig = open_rig(rig, seed)
    assert isinstance(rig, SimRig)
    return rig


def _open_real(checked: CheckedRig, open_camera: Callable[[str], Camera] | None) -> Rig:
    from picker.hardware.errors import ServoSetupError
    from picker.hardware.opencv_camera import OpenCVCamera
    from picker.rigs.real import make_real_rig

    spec, sm = checked.spec, checked.servo_map
    assert spec.intrinsics is not None and checked.camera_model is not None  # check_backend
    device = spec.camera if spec.camera is not None else "0"
    camera: Camera = (
        open_camera(device)
        if open_camera is not None
        else OpenCVCamera(int(device) if device.isdigit() else device)
    )
    models = (sm, checked.model, checked.camera_model)
    try:
        return make_real_rig(
            sm.path, camera, spec.intrinsics, mount=spec.mount, port=spec.port, models=models
        )
    except ServoSetupError as e:
        camera.close()
        if spec.path is None:
            raise
        raise PickerError(f"{spec.path}: arm.servo_map {sm.path}: {e}") from None
    except BaseException:
        camera.close()
        raise
