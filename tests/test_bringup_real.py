"""``picker bringup`` on the real arm's code path, end to end without hardware.

The backend is ``real``: the Dynamixel driver opens the emulated servo bus on a
pseudo-terminal (as the HIL rig's does), and only the USB camera is mocked
(:class:`MockUSBCamera`, handed to the rig through ``Setup.open_camera``): the HIL rig's
simulated camera, rendering what the emulated servos do, with the board lying in its
world where the person is asked to lay it. The emulated hardware is built to a
camera-only truth (the lens and mount off the drawings, the servos as drawn), so the
intrinsics and hand-eye steps have something to find, and the rig opens from the rig
file the earlier steps wrote (the drawn lens as the aiming guess before the lens is
calibrated).

Not reached: a physical camera and arm, and the joints step with a person at the keyboard
(stubbed as passed here: the emulated servos are as drawn).

Kept short (each frame's board detection is the cost): 8 views planned 30 px inside the
image, 5 + 1 poses of 300 candidates, a 20 degree spread (the steps' constants patched),
the joints at the MX-28's top speed, 20 ms of settling; the figures asserted are looser
than the full steps' targets accordingly.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from picker.bringup import StepResult, bring_up, new_setup
from picker.bringup import board as bb
from picker.bringup import hand_eye as bh
from picker.bringup import intrinsics as bi
from picker.calibration.hand_eye import compare_poses
from picker.calibration.mount import CameraMount, load_mount, save_mount
from picker.camera import load_camera
from picker.dynamixel.servo_map import load_servo_map
from picker.geometry import inv_T, make_T
from picker.kinematics import ArmModel
from picker.paths import data_path, default_scene_path, sim_camera_path
from picker.rigs.hil import HilRig, make_hil_rig
from picker.rigs.spec import load_rig_spec
from picker.sim.boards import place_board
from picker.sim.servo_bus import ServoBusEmulator
from picker.sim.truth import load_truth, true_arm_model, true_camera

pytestmark = pytest.mark.realtime

CAMERA_TRUTH = """
[camera]
fx_percent = 2.5
fy_percent = 2.1
cx_px = 4.0
cy_px = -3.0
dk1 = 0.06

[mount]
translation_mm = [3.0, -2.0, 4.0]
rotation_deg = [1.5, -2.0, 1.0]
"""


class MockUSBCamera:
    """A mock of the USB camera (the one part of the real rig that is mocked): each
    ``read`` is the HIL rig's simulated camera frame, rendered through the true lens from
    where the emulated servos hold the arm. ``close`` leaves it running: every camera step
    opens and closes the real rig, as it would a webcam."""

    paced = True

    def __init__(self, hil: HilRig) -> None:
        self.hil = hil
        self.model = hil.camera_model

    def read(self):
        return self.hil.camera.read()

    def close(self) -> None:
        pass


def _fast_map(folder: Path) -> Path:
    """arm4's servo map with the joints at the MX-28's top speed (the test's time is the
    moves'); the URDF named by its absolute path."""
    text = data_path("hardware", "arm4.toml").read_text()
    text = re.sub(r"max_velocity = [0-9.]+", "max_velocity = 5.5", text)
    text = re.sub(r"max_acceleration = [0-9.]+", "max_acceleration = 35.0", text)
    text = text.replace('urdf = "arm4.urdf"', f'urdf = "{data_path("hardware", "arm4.urdf")}"')
    path = folder / "fast_arm4.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("real")
    (tmp / "truth.toml").write_text(CAMERA_TRUTH)
    truth = load_truth(tmp / "truth.toml")
    drawing = _fast_map(tmp)
    hil = make_hil_rig(None, 1, arm=load_servo_map(drawing), truth=truth)
    place_board(hil.world, bb.BOARD, bb.BOARD_XY)  # where the person lays it
    hil.arm.close()  # the emulated bus is the real rig's now (the port opens exclusively)
    devices: list[str] = []
    prompts: list[str] = []

    def open_camera(device: str) -> MockUSBCamera:
        devices.append(device)
        return MockUSBCamera(hil)

    try:
        with pytest.MonkeyPatch.context() as mp:
            for mod, name, value in [
                (bi, "MIN_VIEWS", 8), (bi, "MAX_VIEWS", 8), (bi, "EVERY", 1),
                (bi, "MAX_FOCAL_STD_PERCENT", 1.0),
                (bi, "MIN_COVERAGE", {"X": 0.3, "Y": 0.3, "Size": 0.2, "Skew": 0.1}),
                (bh, "VIEWS", 5), (bh, "HOLDOUT", 1), (bh, "MIN_SPREAD_DEG", 20.0),
                (bh, "CANDIDATES", 300),
                (bi, "MARGIN_PX", 30.0), (bb, "SETTLE_S", 0.02),
            ]:  # fmt: skip
                mp.setattr(mod, name, value)
            setup = new_setup(
                tmp / "rig", "real", truth=None, seed=1, scene=default_scene_path(),
                drawing=drawing, detector=str(data_path("models", "blocks")),
                port=hil.emulator.port, camera="7", log=lambda line: None,
            )  # fmt: skip
            setup.ask, setup.open_camera = prompts.append, open_camera
            person = {"joints": lambda s: StepResult("pass", "by hand (not tested here)")}
            state, ok = bring_up(setup, pick=False, log=lambda line: None, steps=person)
            aiming = setup.folder / "rig_aiming.toml"
            # a bring-up stopped before the camera steps writes none: the step tests say why
            lens_guess = aiming.read_text() if aiming.is_file() else ""
        yield setup, state, ok, truth, drawing, devices, prompts, lens_guess
    finally:
        hil.camera.close()
        hil.emulator.stop()


def test_every_step_passes_on_the_real_backend(real) -> None:
    setup, state, ok, *_ = real
    assert ok, {k: (r.figure, r.advice) for k, r in state.steps.items()}
    assert [s for s, r in state.steps.items() if r.passed] == [
        "port-and-bus", "joints", "intrinsics", "hand-eye", "verify",
    ]  # fmt: skip
    assert max(state.steps["verify"].data["reprojection_px"]) < 1.5


def test_the_lens_recovered_is_the_cameras_not_the_drawn_one(real) -> None:
    setup, _, _, truth, *_ = real
    nominal = load_camera(sim_camera_path())
    true, got = true_camera(truth, nominal), load_camera(setup.path("intrinsics"))
    for k in ("fx", "fy"):
        err = abs(getattr(got, k) / getattr(true, k) - 1)
        assert err < 0.012, (k, getattr(got, k), getattr(true, k))  # the drawn lens: 2.1-2.5 %
    assert abs(got.cx - true.cx) < 3 and abs(got.cy - true.cy) < 3


def test_the_mount_recovered_is_the_cameras_not_the_drawn_one(real) -> None:
    setup, _, _, truth, drawing, *_ = real
    sm = load_servo_map(drawing)
    nominal = ArmModel(sm.urdf, sm.joint_names)
    built = true_arm_model(truth, nominal)
    mount = load_mount(setup.path("mount"))
    q0 = np.zeros(nominal.nq)
    T_true = inv_T(built.fk(q0, mount.parent)) @ built.fk(q0, "camera")
    T_drawn = inv_T(nominal.fk(q0, mount.parent)) @ nominal.fk(q0, "camera")
    mm, deg = compare_poses(mount.T_parent_frame, T_true)
    mm_drawn, deg_drawn = compare_poses(T_drawn, T_true)
    assert deg < 0.5 and deg_drawn > 2.5, (deg, deg_drawn)
    assert mm < mm_drawn, (mm, mm_drawn)


def test_the_person_lays_the_board_once_and_the_rig_files_camera_is_opened(real) -> None:
    setup, _, _, _, _, devices, prompts, _ = real
    assert len(prompts) == 1 and bb.LAY_BOARD in prompts[0]  # once a run, not every step
    assert "200 mm straight in front of the waist axis" in prompts[0]
    assert bb.LAY_BOARD in setup.path("log").read_text()
    assert devices == ["7", "7", "7"]  # intrinsics, hand-eye, verify: the rig file's device


def test_the_rig_file_names_the_calibrated_lens_and_mount(real) -> None:
    setup, *_, lens_guess = real
    spec = load_rig_spec(setup.path("rig"))
    assert spec.backend == "real" and spec.camera == "7"
    assert spec.intrinsics == setup.path("intrinsics") and spec.mount == setup.path("mount")
    assert "sim_camera.yaml" not in setup.path("rig").read_text()  # never the guess
    assert 'sim_camera.yaml"   # the drawn lens: a guess' in lens_guess


def test_the_board_corners_are_the_boards_geometry_at_its_mark() -> None:
    """The real arm's board (from its geometry at BOARD_XY) is where the simulator lays
    its prop (which lies 0.5 mm up, printed on card)."""
    from picker.sim.scene import load_scene
    from picker.sim.world import make_world

    prop = place_board(make_world(load_scene(default_scene_path()), 0), bb.BOARD, bb.BOARD_XY)
    got = bb.board_corners_world()
    np.testing.assert_allclose(got[:, :2], prop.corners_world()[:, :2], atol=1e-12)
    assert np.all(got[:, 2] == 0.0)
    span = got.max(axis=0) - got.min(axis=0)  # 8 x 18 mm across, 5 x 18 mm along x
    np.testing.assert_allclose(span[:2], [0.090, 0.144], atol=1e-9)


def test_the_real_rig_opens_with_a_mount_that_cannot_look_straight_down(tmp_path) -> None:
    """A hand-eye mount rolled 2.7 degrees off the drawn one (about the camera's y axis,
    which no joint of arm4 turns about): the survey pose is the nearest the arm can do (an
    exact IK of it raised, so the real rig did not open)."""
    from picker.geometry import rot_y
    from picker.interfaces import Frame
    from picker.rigs.real import make_real_rig

    class BlankUSBCamera:
        """A mock of the USB camera: one grey 640 x 480 frame (only its size is read)."""

        paced, model = True, None

        def read(self) -> Frame:
            return Frame(np.full((480, 640, 3), 128, np.uint8), 0.0, 0)

        def close(self) -> None:
            pass

    sm = load_servo_map(data_path("hardware", "arm4.toml"))
    nominal = ArmModel(sm.urdf, sm.joint_names)
    parent, q0 = nominal.mount_parent("camera"), np.zeros(nominal.nq)
    roll = make_T(rot_y(np.radians(2.7)), np.zeros(3))
    T = inv_T(nominal.fk(q0, parent)) @ nominal.fk(q0, "camera") @ roll
    save_mount(CameraMount(parent, T), tmp_path / "mount.yaml")
    with ServoBusEmulator(sm) as emu:
        emu.step(0.0)
        rig = make_real_rig(
            sm.path, BlankUSBCamera(), sim_camera_path(), mount=tmp_path / "mount.yaml",
            port=emu.port,
        )  # fmt: skip
        with rig:
            T_cam = rig.model.fk(rig.q_home, "camera")
            assert -T_cam[2, 2] > np.cos(np.radians(4.0))  # looking down, within the roll
            np.testing.assert_allclose(T_cam[:2, 3], [0.20, 0.0], atol=0.01)  # over the table
