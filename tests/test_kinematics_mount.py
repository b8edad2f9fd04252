"""ArmModel's mount walk: which link a fixed frame hangs from, and frames that hang from
none on the arm's chain (a gripper frame) refused by name instead of looping forever."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from picker.dynamixel.servo_map import load_servo_map
from picker.kinematics import ArmModel
from picker.paths import data_path

REPO = Path(__file__).resolve().parents[1]


def _arm(name: str) -> ArmModel:
    sm = load_servo_map(data_path("hardware", f"{name}.toml"))
    return ArmModel(sm.urdf, sm.joint_names)


@pytest.mark.parametrize(("name", "parent"), [("arm4", "wrist_link"), ("arm5", "wrist_roll_link")])
def test_camera_and_tool_hang_from_the_flange(name: str, parent: str) -> None:
    arm = _arm(name)
    assert arm.mount_parent("camera") == parent
    assert arm.mount_parent("tool") == parent


@pytest.mark.parametrize("frame", ["gripper", "gripper_finger_link"])
def test_gripper_frame_mount_is_an_error_not_a_hang(frame: str, tmp_path: Path) -> None:
    """A camera-mount file naming a gripper frame, loaded as `picker run --port` does: the
    old parent walk spun forever (pinocchio's reduced model gives the locked gripper joint's
    frame itself as parent). Run in a child with a timeout so a hang fails the test."""
    mount = tmp_path / "camera_mount.yaml"
    mount.write_text(
        f"parent: wrist_roll_link\nframe: {frame}\ntranslation_m: [0.03, 0, 0.035]\n"
        "rotation_thetau_rad: [0, 0, 0]\n"
    )
    code = (
        "import sys\n"
        "from picker.rigs.real import load_models\n"
        "from picker.errors import PickerError\n"
        "try:\n"
        f"    load_models('arm5.toml', 'sim_camera.yaml', {str(mount)!r})\n"
        "except PickerError as e:\n"
        "    print(e); sys.exit(2)\n"
    )
    try:
        r = subprocess.run(
            [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=30
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"loading a mount on {frame!r} hangs")
    assert r.returncode == 2, r.stdout + r.stderr
    assert f"{frame!r}" in r.stdout and "flange" in r.stdout, r.stdout


@pytest.mark.parametrize("frame", ["gripper", "gripper_finger_link", "universe", "wrist_link"])
def test_frames_off_the_flange_chain_are_refused(frame: str) -> None:
    from picker.errors import ConfigError

    with pytest.raises(ConfigError, match=repr(frame)):
        _arm("arm5").mount_parent(frame)


@pytest.mark.parametrize(("name", "rolls"), [("arm4", False), ("arm5", True)])
def test_has_wrist_roll(name: str, rolls: bool) -> None:
    arm = _arm(name)
    assert arm.has_wrist_roll is rolls


def test_a_bad_mount_file_is_named_with_its_key(tmp_path: Path) -> None:
    """The fault is in the mount file, so the message names it (and the key), not the URDF."""
    from picker.calibration.mount import calibrated_model
    from picker.errors import ConfigError

    mount = tmp_path / "camera_mount.yaml"
    body = "translation_m: [0.03, 0, 0.035]\nrotation_thetau_rad: [0, 0, 0]\n"
    mount.write_text("parent: wrist_roll_link\nframe: gripper_finger_link\n" + body)
    with pytest.raises(ConfigError) as e:
        calibrated_model(_arm("arm5"), mount)
    assert e.value.path == str(mount) and e.value.key == "frame"
    assert "'gripper_finger_link'" in str(e.value) and "arm5.urdf" in str(e.value)
    mount.write_text("parent: flange\nframe: camera\n" + body)
    with pytest.raises(ConfigError) as e:
        calibrated_model(_arm("arm5"), mount)
    assert e.value.path == str(mount) and e.value.key == "parent"
    assert "hangs from 'wrist_roll_link' in arm5.urdf" in str(e.value)
