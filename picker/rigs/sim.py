"""A complete simulated rig: world, arm, camera and clock built from a scene and a seed."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from picker.camera import CameraModel, load_camera
from picker.clock import SimClock
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.kinematics import ArmModel
from picker.paths import data_path
from picker.poses import survey_configuration
from picker.sim.arm import SimArm
from picker.sim.camera import SimCamera
from picker.sim.scene import Scene, load_scene
from picker.sim.world import World, make_world


@dataclass
class SimRig:
    scene: Scene
    world: World
    servo_map: ServoMap
    model: ArmModel
    clock: SimClock
    arm: SimArm
    camera: SimCamera
    q_survey: np.ndarray


def load_rig_parts(
    scene: str | Path | Scene | None, arm: str | None, camera: str | Path | CameraModel | None
) -> tuple[Scene, ServoMap, ArmModel, CameraModel]:
    """Scene, servo map, kinematic model and camera model, defaults filled in."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene if scene is not None else data_path("sim", "default.toml"))
    servo_map = load_servo_map(data_path("hardware", f"{arm or scene.arm}.toml"))
    model = ArmModel(servo_map.urdf, servo_map.joint_names)
    if not isinstance(camera, CameraModel):
        camera = load_camera(
            camera if camera is not None else data_path("calibration", "sim_camera.yaml")
        )
    return scene, servo_map, model, camera


def make_rig(
    scene: str | Path | Scene | None = None,
    seed: int = 0,
    *,
    arm: str | None = None,
    camera: str | Path | CameraModel | None = None,
    randomize_lighting: bool = True,
) -> SimRig:
    """Build the simulated rig, with the arm resting in the survey pose, torque on.

    Args:
        scene: a scene file or Scene (default ``sim/default.toml``).
        seed: draws the world (blocks) and the per-frame lighting.
        arm: an arm description name in ``hardware/`` (overrides the scene's).
        camera: a camera file or model (default ``calibration/sim_camera.yaml``).
    """
    scene, servo_map, model, camera = load_rig_parts(scene, arm, camera)
    world = make_world(scene, seed)
    clock = SimClock()
    q_survey = survey_configuration(model, world.T_world_base)
    sim_arm = SimArm(servo_map, model, clock, world, q0=q_survey)
    sim_arm.enable()
    cam = SimCamera(
        camera,
        world,
        lambda: sim_arm.T_world_frame("camera"),
        clock,
        seed=seed,
        randomize_lighting=randomize_lighting,
    )
    return SimRig(scene, world, servo_map, model, clock, sim_arm, cam, q_survey)
