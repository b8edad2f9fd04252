"""``picker bringup --sim`` on the worn arm: every step passes and recovers the truth
(sim/truths/worn_arm.toml) within the issue's tolerances; the hand-eye step refuses poses
that turn about one axis only, naming the axis to add; no pose goes below the table.

One bring-up (without the first pick) is shared by the module: its capture is the cost
(about 40 rendered views).
"""

from __future__ import annotations

import numpy as np
import pytest

from picker.bringup import bring_up, new_setup
from picker.bringup import hand_eye as he
from picker.bringup.board import pose_problem
from picker.camera import load_camera
from picker.geometry import make_T, rot_z
from picker.paths import data_path, default_scene_path, sim_camera_path


@pytest.fixture(scope="module")
def worn(tmp_path_factory):
    setup = new_setup(
        tmp_path_factory.mktemp("bringup") / "worn", "sim",
        truth=str(data_path("sim", "truths", "worn_arm.toml")), seed=1,
        scene=default_scene_path(), drawing=data_path("hardware", "arm4.toml"),
        detector="truth", log=lambda line: None,
    )  # fmt: skip
    state, ok = bring_up(setup, pick=False, log=lambda line: None)
    return setup, state, ok


def test_every_step_passes_on_the_worn_arm(worn) -> None:
    _, state, ok = worn
    assert ok, {k: (r.figure, r.advice) for k, r in state.steps.items()}
    assert all(r.passed for r in state.steps.values())


def test_the_truth_is_recovered_within_the_targets(worn) -> None:
    _, state, _ = worn
    d = {k: r.data for k, r in state.steps.items()}
    assert d["joints"]["error_ticks_max"] <= 2
    assert d["intrinsics"]["focal_error_percent"] < 0.3  # nominal lens: 2.5 % off
    assert d["intrinsics"]["rms_px"] < 0.3
    assert d["hand-eye"]["mount_error_mm"] < 1.0  # nominal mount: 5.4 mm off
    assert d["hand-eye"]["mount_error_deg"] < 0.3  # nominal: 2.7 deg off
    assert d["hand-eye"]["spread_deg"] >= 30
    # the lens and mount refined together through the arm's poses (worn arm: the lens step
    # left focal 0.10 % off; refined 0.007 %, the mount 0.04 mm 0.004 deg off)
    assert d["hand-eye"]["focal_error_percent"] < 0.05
    assert d["hand-eye"]["mount_error_mm"] < 0.3 and d["hand-eye"]["mount_error_deg"] < 0.05
    assert d["hand-eye"]["refine_rms_px"] < d["hand-eye"]["refine_rms_px_start"]
    assert max(d["verify"]["reprojection_px"]) < 1.5
    assert sum(r.rig_s for r in state.steps.values()) < 600


def test_the_rig_file_names_the_calibrated_files(worn) -> None:
    from picker.rigs.checks import check_rig
    from picker.rigs.spec import load_rig_spec

    setup, _, _ = worn
    spec = load_rig_spec(setup.path("rig"))
    assert spec.servo_map == setup.path("servo_map")
    assert spec.intrinsics == setup.path("intrinsics") and spec.mount == setup.path("mount")
    assert spec.truth == str(setup.path("truth")) and spec.drawing is not None
    checked = check_rig(spec)  # every file against the others, the mount not stale
    assert checked.camera_model is not None
    fx_nominal = load_camera(sim_camera_path()).fx
    assert abs(checked.camera_model.fx / fx_nominal - 1.025) < 0.003  # fx_percent = 2.5


def test_hand_eye_refuses_poses_about_one_axis(worn, tmp_path, monkeypatch) -> None:
    """Flange poses that only turn about its z axis cannot fix the mount: the step fails
    before solving and says which axis to add."""
    setup, _, _ = worn
    X = make_T(rot_z(0.3), [0.01, 0.02, 0.03])
    T_flange = [
        make_T(rot_z(a), [0.2, 0.01 * i, 0.3]) for i, a in enumerate(np.radians(range(0, 80, 5)))
    ]
    board = make_T(np.eye(3), [0.2, 0.0, 0.0])
    T_board = [np.linalg.inv(Tf @ X) @ board for Tf in T_flange]
    names = [f"pose{i:02d}" for i in range(len(T_flange))]
    fake = (names, T_flange, T_board, [None] * len(names), [[0.0] * 4] * len(names), "wrist", 0.0)
    monkeypatch.setattr(he, "_capture", lambda s, c: fake)
    r = he.step_hand_eye(setup)
    assert r.status == "fail" and "turn the wrist about its" in r.advice
    assert "about its z axis" not in r.advice


def test_no_pose_goes_below_the_table() -> None:
    from picker.rigs.sim import make_rig

    with make_rig(None, 1) as rig:
        q = rig.q_home.copy()
        q[1:3] += 0.8  # shoulder and elbow down: the camera into the table
        assert "camera" in pose_problem(rig.model, q, rig.world.T_world_base)
        assert pose_problem(rig.model, rig.q_home, rig.world.T_world_base) == ""
        assert "limits" in pose_problem(rig.model, rig.q_home + 5.0, rig.world.T_world_base)
