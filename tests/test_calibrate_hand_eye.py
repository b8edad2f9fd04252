"""Hand-eye: the ViSP Franka data against the published mount, the simulated arm against
its true mount, pose files, pairing, and the mount file the rig loads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _calib_helpers import cached_sim_capture, rendered_set

from picker.calibration.hand_eye import (
    HandEyeError,
    board_pose,
    calibrate_hand_eye,
    compare_poses,
    load_pose_file,
    pair_by_number,
    pose_from_vector,
)
from picker.calibration.mount import (
    CameraMount,
    apply_mount,
    calibrated_model,
    load_mount,
    save_mount,
)
from picker.camera import CameraModel, save_opencv_yaml, sim_camera
from picker.cli import _calibration_sources as sources
from picker.cli import main
from picker.errors import ConfigError
from picker.geometry import make_T, rot_x
from picker.kinematics import ArmModel
from picker.paths import data_path

#: ViSP's published eMc for the data (tutorial-calibration-extrinsic-eye-in-hand).
VISP_EMC = pose_from_vector([0.05772, -0.03392, -0.04228, 0.00178, 0.00917, 1.58178])


@pytest.fixture
def visp_camera(tmp_path: Path) -> Path:
    K = np.array([[607.5931, 0, 323.4628], [0, 607.5750, 243.2553], [0, 0, 1]])
    path = tmp_path / "visp_camera.yaml"
    save_opencv_yaml(CameraModel(K, np.zeros(5), 640, 480), path)
    return path


def test_refdata_recovers_the_published_mount(
    refdata: Path, visp_camera: Path, tmp_path: Path, capsys
) -> None:
    d = refdata / "visp-eye-in-hand"
    out = tmp_path / "mount.yaml"
    args = ["calibrate", "hand-eye", "--images", str(d), "--poses", str(d), "--quiet"]
    args += ["--calibration", str(visp_camera), "--size", "9x6", "--square", "0.0236"]
    args += ["--method", "park", "--json", "--out", str(out)]
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("translation_m", "rotation_thetau_rad", "residual_deg", "residual_mm"):
        assert key in res
    T = pose_from_vector(res["translation_m"] + res["rotation_thetau_rad"])
    mm, deg = compare_poses(T, VISP_EMC)
    assert mm < 1.0 and deg < 0.2, (mm, deg)
    assert res["views"] == 8 and res["pairs"] == 28
    # ViSP reports a mean residual of 0.456 deg / 5.41 mm on this real data: ours is alike.
    assert 0.2 < res["residual_deg"] < 1.0 and 2.0 < res["residual_mm"] < 10.0
    mount = load_mount(out)
    assert mount.parent == "flange"
    np.testing.assert_allclose(mount.T_parent_frame, T, atol=1e-12)


def test_sim_arm_recovers_its_true_mount() -> None:
    sess = rendered_set("chessboard")
    cam = sim_camera()
    T_flange = [sess.fk_parent(v.extra["q"]) for v in sess.views]  # encoder-quantised q
    T_board = [board_pose(v.record.detection, cam)[0] for v in sess.views]
    res = calibrate_hand_eye(T_flange, T_board, "park")
    mm, deg = compare_poses(res.T_flange_camera, sess.T_parent_camera)
    assert mm < 1.0 and deg < 0.2, (mm, deg)
    assert res.pair_rot_deg.mean() < 0.2 and res.pair_trans_mm.mean() < 1.0


def test_sim_hand_eye_survives_half_a_tick_of_encoder_error() -> None:
    """The sim's shafts settle exactly on the commanded tick, so its (quantised) readings
    equal the truth; a real servo's shaft rests anywhere within the tick it reports. Readings
    off by up to half a tick (0.044 deg) on every joint still give the mount within target."""
    sess = rendered_set("chessboard")
    cam = sim_camera()
    rng = np.random.default_rng(7)
    half_tick = np.pi / 4096
    T_flange = [
        sess.fk_parent(v.extra["q"] + rng.uniform(-half_tick, half_tick, v.extra["q"].shape))
        for v in sess.views
    ]
    T_board = [board_pose(v.record.detection, cam)[0] for v in sess.views]
    res = calibrate_hand_eye(T_flange, T_board, "park")
    mm, deg = compare_poses(res.T_flange_camera, sess.T_parent_camera)
    assert mm < 1.0 and deg < 0.2, (mm, deg)


def test_cli_sim_hand_eye(capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    # The same capture as the CLI's default (board, 20 views, seed 1), taken once per session.
    monkeypatch.setattr(sources, "sim_capture", cached_sim_capture)
    assert main(["calibrate", "hand-eye", "--sim", "--json", "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["truth"]["error_mm"] < 1.0 and res["truth"]["error_deg"] < 0.2


def test_pose_files_and_pairing(tmp_path: Path) -> None:
    p = tmp_path / "rPe1.yaml"
    p.write_text(
        "rows: 6\ncols: 1\ndata:\n  - [0.1]\n  - [0.2]\n  - [0.3]\n  - [0]\n  - [0]\n"
        "  - [1.5707963267948966]\n"
    )
    T = load_pose_file(p)
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    (tmp_path / "bad.yaml").write_text("data: [1, 2, 3]\n")
    with pytest.raises(ConfigError, match="expected 6 numbers"):
        load_pose_file(tmp_path / "bad.yaml")
    assert pair_by_number(["img2.png", "img10.png"], ["rPe10.yaml", "rPe2.yaml"]) == [
        ("img2.png", "rPe2.yaml"),
        ("img10.png", "rPe10.yaml"),
    ]
    with pytest.raises(HandEyeError, match="fewer poses"):
        pair_by_number(["img1.png", "img2.png"], ["rPe1.yaml"])
    with pytest.raises(HandEyeError, match="img3.png"):
        pair_by_number(["img1.png", "img3.png"], ["rPe1.yaml", "rPe2.yaml"])


def test_degenerate_motion_is_refused() -> None:
    T = [make_T(np.eye(3), [0.1 * i, 0, 0]) for i in range(4)]
    with pytest.raises(HandEyeError, match="rotations about two different axes"):
        calibrate_hand_eye(T, T, "park")


def test_mount_file_replaces_the_urdf_mount(tmp_path: Path) -> None:
    model = ArmModel(
        data_path("hardware", "arm4.urdf"), ("waist", "shoulder", "elbow", "wrist_pitch")
    )
    parent = model.mount_parent("camera")
    assert parent == "wrist_link"
    q = np.array([0.2, 0.3, -0.4, 0.5])
    T_nominal = np.linalg.inv(model.fk(q, parent)) @ model.fk(q, "camera")
    T_cal = T_nominal @ make_T(rot_x(0.02), [0.001, -0.002, 0.003])
    path = tmp_path / "camera_mount.yaml"
    save_mount(CameraMount(parent, T_cal, info={"method": "park"}), path)
    assert save_mount(CameraMount(parent, T_cal), path) == tmp_path / "camera_mount.yaml.bak"
    calibrated = apply_mount(model, load_mount(path))
    np.testing.assert_allclose(calibrated.fk(q, "camera"), model.fk(q, parent) @ T_cal, atol=1e-12)
    np.testing.assert_allclose(
        model.fk(q, "camera"), model.fk(q, parent) @ T_nominal, atol=1e-12
    )  # the original model is unchanged
    via_default = calibrated_model(model, path)
    np.testing.assert_allclose(via_default.fk(q, "camera"), calibrated.fk(q, "camera"))
    if not (data_path("calibration", "camera_mount.yaml")).exists():
        assert calibrated_model(model) is model  # no calibrated mount yet: the URDF's
    with pytest.raises(ConfigError, match="hangs from 'wrist_link'"):
        apply_mount(model, CameraMount("flange", T_cal))


class _HandGuidedArm:
    """Stands in for the real arm in `hand-eye --live`: torque off, and at each Enter the
    joint readings of the next recorded view (the frames come from a recorded folder)."""

    def __init__(self, qs: list[np.ndarray]) -> None:
        from picker.dynamixel.servo_map import load_servo_map

        self.servo_map = load_servo_map(data_path("hardware", "arm4.toml"))
        self._qs = iter(qs)
        self.torque = True

    def disable(self) -> None:
        self.torque = False

    def read_positions(self) -> np.ndarray:
        assert not self.torque, "the arm must be limp while it is moved by hand"
        return next(self._qs)

    def __enter__(self) -> _HandGuidedArm:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def test_live_hand_eye_path_on_a_recorded_session(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`hand-eye --live` end to end without hardware: a folder stands in for the camera (the
    real VideoCapture path), a stand-in arm for the servos; Enter records, q finishes."""
    import cv2

    import picker.cli._calibrate_hand_eye as cli_hand_eye

    sess = rendered_set("chessboard")
    views = sess.views[:10]
    folder = tmp_path / "session"
    folder.mkdir()
    for i, v in enumerate(views):
        cv2.imwrite(str(folder / f"frame{i:03d}.png"), v.image)
    monkeypatch.setattr(
        cli_hand_eye, "open_arm", lambda args: _HandGuidedArm([v.extra["q"] for v in views])
    )
    answers = iter([""] * len(views) + ["q"])
    monkeypatch.setattr("builtins.input", lambda prompt="": next(answers))
    cam = tmp_path / "sim.yaml"
    save_opencv_yaml(sim_camera(), cam)
    out = tmp_path / "mount.yaml"
    argv = ["calibrate", "hand-eye", "--live", "--device", str(folder), "--calibration", str(cam)]
    argv += ["--size", "9x6", "--square", "0.018", "--json", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["views"] == len(views)
    mount = load_mount(out)
    assert mount.parent == "wrist_link"
    mm, deg = compare_poses(mount.T_parent_frame, sess.T_parent_camera)
    assert mm < 1.0 and deg < 0.2, (mm, deg)
