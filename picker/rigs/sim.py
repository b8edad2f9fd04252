"""The simulated rig: world, arm, camera and clock built from a scene and a seed.

Everything runs in-process on a deterministic :class:`~picker.clock.SimClock` (faster than
real time). The arm and the renderer use the *true* arm model and camera; the controller's
beliefs (``rig.model``, ``rig.camera_model``) are the nominal ones (the drawings) unless the
caller gives others (a benchmark perturbs them, as calibration errors would). Without a
truth file (:mod:`picker.sim.truth`) the truth is the drawings; with one, the servos read
through their horns' offsets and stop at their hard stops, and the camera renders with the
true lens from the true mount, none of which the controller is told.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from picker.camera import CameraModel, load_camera
from picker.clock import SimClock
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.errors import ConfigError
from picker.interfaces import JointVector
from picker.kinematics import ArmModel
from picker.paths import data_path, default_scene_path, sim_camera_path
from picker.poses import survey_configuration
from picker.rigs.drills import SimDrills
from picker.sim.arm import SimArm
from picker.sim.camera import SimCamera
from picker.sim.scene import Scene, load_scene
from picker.sim.truth import (
    HornTruth,
    ServoTruth,
    Truth,
    horn_truth,
    load_truth,
    random_truth,
    servo_truths,
    true_arm_model,
    true_camera,
)
from picker.sim.world import TableDriver, World, make_world

#: Mixed into a seed for drawing a random truth, so that it is not the world's stream.
_TRUTH_STREAM = 0x7207


@dataclass
class SimRig:
    """A :class:`picker.interfaces.Rig` on the simulator, plus the truth it knows.

    Attributes:
        model: the controller's kinematic model (its belief of the camera mount).
        camera_model: the controller's camera model (its belief of the intrinsics).
        true_model: the arm as simulated (what the arm and the renderer use).
        q_home: the survey pose the arm starts in [rad], as its encoders read it.
        truth: the truth file the hardware was built to (None: the drawings).
    """

    scene: Scene
    world: World
    servo_map: ServoMap
    model: ArmModel
    clock: SimClock
    arm: SimArm
    camera: SimCamera
    q_home: JointVector
    camera_model: CameraModel
    true_model: ArmModel
    truth: Truth | None = None
    _drills: SimDrills | None = field(default=None, init=False, repr=False)

    @property
    def q_survey(self) -> JointVector:
        return self.q_home

    @property
    def drills(self) -> SimDrills:
        """Faults of the simulated arm and camera (:mod:`picker.rigs.drills`); the one
        object per rig, so that an alarm it schedules survives the caller's reference."""
        if self._drills is None:
            self._drills = SimDrills(self.arm, self.camera, self.clock)
        return self._drills

    def close(self) -> None:
        self.arm.stop()
        self.camera.close()

    def __enter__(self) -> SimRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def load_rig_parts(
    scene: str | Path | Scene | None,
    arm: str | ServoMap | None,
    camera: str | Path | CameraModel | None,
) -> tuple[Scene, ServoMap, ArmModel, CameraModel]:
    """Scene, servo map, kinematic model and camera model, defaults filled in (``arm``: an
    arm description's name in ``hardware/``, or a servo map already read: a rig file's)."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene if scene is not None else default_scene_path())
    if isinstance(arm, ServoMap):
        servo_map = arm
    else:
        servo_map = load_servo_map(data_path("hardware", f"{arm or scene.arm}.toml"))
    model = ArmModel(servo_map.urdf, servo_map.joint_names)
    if not isinstance(camera, CameraModel):
        camera = load_camera(camera if camera is not None else sim_camera_path())
    return scene, servo_map, model, camera


def true_parts(
    truth: Truth | None, servo_map: ServoMap, model: ArmModel, camera: CameraModel
) -> tuple[HornTruth | None, ArmModel, CameraModel]:
    """The hardware as built to ``truth``: the servos' horns, the arm model with the true
    camera mount, the true camera; the nominal parts themselves without a truth.

    Raises:
        ConfigError: the truth names a servo the map lacks, or makes no valid camera.
    """
    if truth is None:
        return None, model, camera
    horns = horn_truth(truth, servo_map)
    return horns, true_arm_model(truth, model), true_camera(truth, camera)


def rig_truth(spec: str, scene: Scene, arm: str | ServoMap | None, seed: int) -> Truth:
    """The truth ``picker run --truth`` names, checked against the arm and camera it perturbs.

    Args:
        spec: a truth file, or ``random``: one drawn (:func:`picker.sim.truth.random_truth`)
            from ``seed`` on a stream of its own (the world's draw is not changed).

    Raises:
        ConfigError: the file is bad, or does not fit the arm (naming file and key).
    """
    _, servo_map, model, camera = load_rig_parts(scene, arm, None)
    if spec == "random":
        truth = random_truth(np.random.default_rng([seed, _TRUTH_STREAM]), servo_map, seed)
    else:
        truth = load_truth(spec)
    true_parts(truth, servo_map, model, camera)
    return truth


def rebase_truth(truth: Truth, drawing: ServoMap, servo_map: ServoMap) -> Truth:
    """``truth`` (written against the drawn ``drawing``) as offsets from ``servo_map``,
    a calibrated map of the same servos, so the hardware built from it is the same arm.

    A calibration moves each zero by ``servo_map.zero - drawing.zero`` ticks; the horn's
    offset from the new zero is the truth's minus that (0 when the calibration found it).
    Hard stops are raw ticks and stay. Nothing changes for a servo the maps share a zero.

    Raises:
        ConfigError: the maps have different servos, or the rebased truth does not fit.
    """
    if [s.id for s in drawing.servos] != [s.id for s in servo_map.servos]:
        raise ConfigError(
            servo_map.path, f"servo IDs differ from the drawing {drawing.path}", key="servo"
        )
    entries = servo_truths(truth, drawing)
    servos = []
    for d, c in zip(drawing.servos, servo_map.servos, strict=True):
        e = entries.get(d.id, ServoTruth(d.name))
        moved = c.zero_offset_ticks - d.zero_offset_ticks
        servos.append(ServoTruth(c.name, e.offset_ticks - moved, e.range_ticks))
    out = replace(truth, servos=tuple(servos))
    servo_truths(out, servo_map)  # the rebased offsets still leave each zero on the encoder
    return out


def make_rig(
    scene: str | Path | Scene | None = None,
    seed: int = 0,
    *,
    arm: str | ServoMap | None = None,
    camera: str | Path | CameraModel | None = None,
    randomize_lighting: bool = True,
    belief_model: ArmModel | None = None,
    belief_camera: CameraModel | None = None,
    truth: Truth | None = None,
) -> SimRig:
    """Build the simulated rig, with the arm resting in the survey pose, torque on.

    Args:
        scene: a scene file or Scene (default ``sim/default.toml``).
        seed: draws the world (blocks) and the per-frame lighting.
        arm: an arm description name in ``hardware/`` (overrides the scene's), or a
            servo map (a rig file's: :func:`picker.rigs.open.open_rig`).
        camera: the true camera: a file or model (default ``calibration/sim_camera.yaml``).
        belief_model: the controller's arm model (default: the nominal one, the arm
            description's own camera mount: a hand-eye file measured on a real arm,
            ``calibration/camera_mount.yaml``, describes that arm, not the simulator).
        belief_camera: the controller's camera model (default: the nominal ``camera``).
        truth: how the simulated hardware differs from the drawings (default: it does not).

    Example:
        >>> with make_rig(seed=1) as rig:
        ...     rig.arm.move_to(rig.q_home).shape
        (4,)
    """
    scene, servo_map, model, camera = load_rig_parts(scene, arm, camera)
    horns, true_model, true_cam = true_parts(truth, servo_map, model, camera)
    world = make_world(scene, seed)
    clock = SimClock()
    # before the arm's: blocks are where the table carried them when the fingers close
    clock.subscribe(TableDriver(world, clock).advance)
    q_home = survey_configuration(model, world.T_world_base)
    sim_arm = SimArm(servo_map, true_model, clock, world, q0=q_home, horns=horns)
    sim_arm.enable()
    cam = SimCamera(
        true_cam,
        world,
        lambda: sim_arm.T_world_frame("camera"),
        clock,
        seed=seed,
        randomize_lighting=randomize_lighting,
    )
    return SimRig(
        scene=scene,
        world=world,
        servo_map=servo_map,
        model=belief_model or model,
        clock=clock,
        arm=sim_arm,
        camera=cam,
        q_home=q_home,
        camera_model=belief_camera or camera,
        true_model=true_model,
        truth=truth,
    )
