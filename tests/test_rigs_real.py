"""The real rig's assembly, on what stands in for hardware here: the Dynamixel driver on the
emulated servo bus's pseudo-terminal (a real serial device to the SDK) and the OpenCV camera
replaying a recorded folder of rendered frames (no webcam on this machine). What this
cannot reach: a physical USB camera and arm."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.camera import load_camera, save_opencv_yaml
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import ConfigError
from picker.hardware.opencv_camera import OpenCVCamera
from picker.interfaces import Rig
from picker.paths import data_path
from picker.rigs.real import make_real_rig
from picker.rigs.sim import make_rig
from picker.sim.servo_bus import ServoBusEmulator

SERVO_MAP = data_path("hardware", "arm4.toml")
INTRINSICS = data_path("calibration", "sim_camera.yaml")


@pytest.fixture
def session(tmp_path: Path) -> Path:
    """A recorded session: five rendered frames as frame0000.png ..."""
    rig = make_rig(None, 1)
    folder = tmp_path / "session"
    folder.mkdir()
    for i in range(5):
        cv2.imwrite(str(folder / f"frame{i:04d}.png"), rig.camera.read().image)
    return folder


@pytest.fixture
def bus():
    sm = load_servo_map(SERVO_MAP)
    emu = ServoBusEmulator(sm).start()
    emu.step(0.0)
    yield emu
    emu.stop()


def test_real_rig_opens_on_a_serial_port_and_a_camera(session: Path, bus) -> None:
    camera = OpenCVCamera(session, model=load_camera(INTRINSICS), realtime=False)
    with make_real_rig(SERVO_MAP, camera, INTRINSICS, port=bus.port) as rig:
        assert isinstance(rig, Rig)
        assert rig.arm.torque_enabled  # safe start done: torque on, nothing moved
        q = rig.arm.read_positions()
        np.testing.assert_allclose(q, np.zeros(4), atol=2e-3)  # the emulated arm at q = 0
        assert rig.camera.paced
        assert rig.camera.read().image.shape == (480, 640, 3)
        assert rig.camera_model.fx == pytest.approx(683.23, abs=0.01)


def test_intrinsics_of_another_size_are_refused_before_anything_moves(
    session: Path, bus, tmp_path: Path
) -> None:
    cam = load_camera(INTRINSICS)
    other = tmp_path / "small.yaml"
    small = type(cam)(cam.K * [[0.5], [0.5], [1]], cam.dist, 320, 240)
    save_opencv_yaml(small, other)
    camera = OpenCVCamera(session, realtime=False)
    with pytest.raises(
        ConfigError, match=r"small.yaml: calibrated for 320x240 images, the camera gives 640x480"
    ):
        make_real_rig(SERVO_MAP, camera, other, port=bus.port)
    camera.close()
    assert bus.stats["packets_in"] == 0  # the arm was never spoken to


def test_a_missing_mount_file_is_named(session: Path, bus, tmp_path: Path) -> None:
    camera = OpenCVCamera(session, realtime=False)
    missing = tmp_path / "mount.yaml"
    with pytest.raises(ConfigError, match="mount.yaml"):
        make_real_rig(SERVO_MAP, camera, INTRINSICS, mount=missing, port=bus.port)
    camera.close()
