"""The real rig: the Dynamixel arm on a serial port and a USB camera, with calibration files.

Everything the controller needs is checked before anything moves: the servo map (and its
URDF), the camera intrinsics (their image size against the camera's), the camera mount from
hand-eye calibration (against the URDF's camera link). A missing or mismatched file is an
error naming it; then the driver's safe start (ping and model check of every servo, present
position as goal before torque) runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from picker.calibration.mount import calibrated_model
from picker.camera import CameraModel, load_camera
from picker.clock import WallClock
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.errors import ConfigError
from picker.hardware.arm import DynamixelArm
from picker.interfaces import Camera, JointVector
from picker.kinematics import ArmModel
from picker.paths import resolve
from picker.poses import SURVEY_EYE, camera_down, reach_camera_pose


@dataclass
class RealRig:
    """A :class:`picker.interfaces.Rig` on hardware: the arm on a serial port, a camera.

    Attributes:
        T_world_base: the arm's base in the world frame: the identity (the world is the
            base frame: origin on the table top under the waist axis, x forward, y left,
            z up), as the simulated world's table.
    """

    arm: DynamixelArm
    camera: Camera
    clock: WallClock
    model: ArmModel
    camera_model: CameraModel
    servo_map: ServoMap
    q_home: JointVector
    files: dict[str, str] = field(default_factory=dict)
    T_world_base: np.ndarray = field(default_factory=lambda: np.eye(4))

    def close(self) -> None:
        try:
            self.arm.close()
        finally:
            self.camera.close()

    def __enter__(self) -> RealRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def load_models(
    servo_map: str | Path, intrinsics: str | Path, mount: str | Path | None
) -> tuple[ServoMap, ArmModel, CameraModel]:
    """The servo map, the arm model (with the calibrated mount) and the camera model.

    Raises:
        ConfigError: a file is missing or malformed, or the mount does not fit the URDF.
    """
    sm = load_servo_map(resolve(servo_map, "hardware"))
    # the hand-eye mount in place of the URDF's nominal one: the file given, else
    # calibration/camera_mount.yaml when it exists
    model = calibrated_model(
        ArmModel(sm.urdf, sm.joint_names),
        None if mount is None else resolve(mount, "calibration"),
    )
    cam = load_camera(resolve(intrinsics, "calibration"))
    return sm, model, cam


def make_real_rig(
    servo_map: str | Path,
    camera: Camera,
    intrinsics: str | Path,
    *,
    mount: str | Path | None = None,
    port: str | None = None,
    models: tuple[ServoMap, ArmModel, CameraModel] | None = None,
) -> RealRig:
    """Check the camera against its calibration, then open the arm and enable it (the
    driver's safe start: torque on, holding where it is); nothing has moved.

    Args:
        servo_map: the arm's servo map (``hardware/arm4.toml``).
        camera: the opened camera (``picker.hardware.opencv_camera.OpenCVCamera``).
        intrinsics: its calibration file (OpenCV or ROS YAML).
        mount: the hand-eye camera mount file (default: ``calibration/camera_mount.yaml``
            if it exists, else the URDF's nominal mount).
        port: serial device (default: the servo map's).
        models: what :func:`load_models` returned for these files, when the caller has
            already checked them (so that they are read once).

    Raises:
        ConfigError: a file is missing, malformed or does not match the hardware.
        PickerError: the arm does not answer as its servo map says (nothing moved).
    """
    sm, model, cam_model = models or load_models(servo_map, intrinsics, mount)
    frame = camera.read()
    h, w = frame.image.shape[:2]
    if (w, h) != (cam_model.width, cam_model.height):
        raise ConfigError(
            intrinsics,
            f"calibrated for {cam_model.width}x{cam_model.height} images, the camera gives {w}x{h}",
        )
    arm = DynamixelArm(sm, port=port)
    try:
        arm.open()
        arm.enable()
    except BaseException:  # Ctrl-C too: stop what enable() started (best effort), close
        arm.stop()
        arm.detach()
        raise
    files = {"servo_map": str(sm.path), "intrinsics": str(intrinsics), "mount": str(mount)}
    # best effort: a calibrated mount a few degrees off the drawn one cannot look exactly
    # straight down from the survey point (exactly: an IK error, and no rig at all)
    q_home = reach_camera_pose(model, camera_down(*SURVEY_EYE), best_effort=True)
    return RealRig(arm, camera, WallClock(), model, cam_model, sm, q_home, files)
