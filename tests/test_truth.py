"""A rig whose truth is hidden from the controller (issue 16, item 1).

A truth file perturbs what the simulator and the HIL emulator build (servo horn offsets and
hard stops, the lens, the camera mount); the controller keeps the nominal files. These
tests show that a truth changes what the camera sees and where the servos are, that a
random truth stays in its stated ranges, that a bad file is refused naming file and key,
and that without a truth nothing changes.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from picker.camera import load_camera
from picker.cli import main
from picker.clock import SimClock
from picker.dynamixel.servo_map import load_servo_map
from picker.errors import ConfigError, MotionTimeoutError
from picker.paths import data_path, sim_camera_path
from picker.rigs.hil import make_hil_rig
from picker.rigs.sim import make_rig, rig_truth
from picker.sim.scene import load_scene
from picker.sim.servo_bus import ServoBusEmulator
from picker.sim.truth import (
    RANDOM_FOCAL_PERCENT,
    RANDOM_K1,
    RANDOM_MOUNT_DEG,
    RANDOM_MOUNT_MM,
    RANDOM_OFFSET_TICKS,
    RANDOM_STOP_BEYOND_RAD,
    CameraTruth,
    MountTruth,
    ServoTruth,
    Truth,
    horn_truth,
    load_truth,
    random_truth,
    save_truth,
    servo_truths,
    true_camera,
)

WORN = data_path("sim", "truths", "worn_arm.toml")
ARM4 = data_path("hardware", "arm4.toml")
TICK = 2 * math.pi / 4096  # one MX-28 tick [rad]
OFFSETS = {"waist": 37, "shoulder": -64, "elbow": 88, "wrist_pitch": -25, "gripper": 12}


def _file(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "truth.toml"
    p.write_text(text, encoding="utf-8")
    return p


def _offsets_only() -> Truth:
    return Truth("offsets", tuple(ServoTruth(k, v) for k, v in OFFSETS.items()))


# -- smoke ---------------------------------------------------------------------------------


class TestSmoke:
    def test_the_shipped_truth_file_loads_and_fits_both_arms(self) -> None:
        t = load_truth(WORN)
        assert {s.key: s.offset_ticks for s in t.servos} == OFFSETS
        assert t.camera.fx_percent == 2.5 and t.mount.translation_mm == (3.0, -2.0, 4.0)
        for arm in ("arm4", "arm5"):
            assert rig_truth(str(WORN), load_scene(data_path("sim", "default.toml")), arm, 0)

    def test_a_rig_builds_to_a_truth_and_the_controller_keeps_the_nominal_models(self) -> None:
        nominal = make_rig(None, 1)
        rig = make_rig(None, 1, truth=load_truth(WORN))
        assert rig.camera_model == nominal.camera_model == load_camera(sim_camera_path())
        assert rig.camera.model != rig.camera_model  # the lens renders true
        q = rig.q_home
        np.testing.assert_array_equal(rig.model.fk(q, "camera"), nominal.model.fk(q, "camera"))
        assert not np.allclose(rig.true_model.fk(q, "camera"), rig.model.fk(q, "camera"))
        assert rig.truth is not None and rig.servo_map == nominal.servo_map

    @pytest.mark.parametrize("seed", [0, 1])
    def test_a_drawn_truth_saved_loads_back_the_same(self, tmp_path, seed) -> None:
        sm = load_servo_map(ARM4)
        for t in (random_truth(np.random.default_rng(seed), sm, seed), load_truth(WORN)):
            p = tmp_path / "saved.toml"
            save_truth(t, p)
            assert replace(load_truth(p), path=t.path) == t


# -- correctness ---------------------------------------------------------------------------


class TestCorrectness:
    def test_a_truth_of_zeros_builds_the_rig_without_a_truth(self) -> None:
        """Every applied change is a change from the drawings: none gives the same rig."""
        a, b = make_rig(None, 3), make_rig(None, 3, truth=Truth("zeros", (ServoTruth("elbow"),)))
        np.testing.assert_array_equal(a.camera.read().image, b.camera.read().image)
        assert a.camera.model == b.camera.model
        for r in (a, b):
            r.arm.move_to(r.q_home + 0.05)
            r.arm.set_gripper(0.02)
            r.clock.sleep(0.3)
        np.testing.assert_array_equal(a.arm.read_positions(), b.arm.read_positions())
        np.testing.assert_array_equal(a.arm.q_true, b.arm.q_true)
        assert a.arm.read_gripper() == b.arm.read_gripper()

    def test_a_truth_changes_the_rendered_frame_of_the_same_scene_and_pose(self) -> None:
        frames = []
        worn = load_truth(WORN)
        for truth in (None, None, worn):
            rig = make_rig(None, 3, randomize_lighting=False, truth=truth)
            off = horn_truth(truth, rig.servo_map).offset_rad if truth else 0.0
            rig.arm.set_state(rig.q_home + off)  # the same true pose for every rig
            np.testing.assert_allclose(rig.arm.q_true, rig.q_home, atol=1e-12)
            frames.append(rig.camera.read().image.astype(float))
        assert np.array_equal(frames[0], frames[1])  # the same rig renders the same frame
        assert np.abs(frames[2] - frames[0]).mean() > 2.0

    def test_a_fiducial_moves_as_the_true_intrinsics_predict(self) -> None:
        lens = Truth("lens", camera=CameraTruth(fx_percent=4.0, fy_percent=-3.0, cx_px=5.0,
                                                 cy_px=-4.0, dk1=0.08))  # fmt: skip
        nominal = make_rig(None, 2, randomize_lighting=False)
        rig = make_rig(None, 2, randomize_lighting=False, truth=lens)
        _, t0 = nominal.camera.read_with_truth()
        _, t1 = rig.camera.read_with_truth()
        np.testing.assert_allclose(t1.T_world_camera, t0.T_world_camera, atol=1e-12)
        cam0, cam1 = nominal.camera.model, rig.camera.model
        assert cam1 == true_camera(lens, cam0)
        moved, seen = 0.0, 0
        for b0, b1 in zip(t0.blocks, t1.blocks, strict=True):
            assert b0.id == b1.id
            ok = cam0.in_image(b0.fiducials_px) & cam1.in_image(b1.fiducials_px)
            seen += int(ok.sum())
            if not ok.any():
                continue
            xy = cam0.normalize(b0.fiducials_px[ok])  # the ray of each fiducial
            rays = np.column_stack([xy, np.ones(len(xy))])
            np.testing.assert_allclose(b1.fiducials_px[ok], cam1.project(rays), atol=1e-6)
            moved = max(moved, float(np.abs(b1.fiducials_px[ok] - b0.fiducials_px[ok]).max()))
        assert seen >= 8 and moved > 5.0  # px: the change is there to see

    def test_the_true_mount_moves_the_rendered_camera_in_its_own_axes(self) -> None:
        mount = Truth("mount", mount=MountTruth((3.0, -2.0, 4.0), (1.5, -2.0, 1.0)))
        _, t0 = make_rig(None, 2).camera.read_with_truth()
        _, t1 = make_rig(None, 2, truth=mount).camera.read_with_truth()
        np.testing.assert_allclose(t1.T_world_camera, t0.T_world_camera @ mount.mount.T_delta,
                                   atol=1e-9)  # fmt: skip
        assert np.linalg.norm(t1.T_world_camera[:3, 3] - t0.T_world_camera[:3, 3]) == (
            pytest.approx(math.sqrt(9 + 4 + 16) / 1000, abs=1e-9)
        )

    def test_sim_servos_read_their_true_angle_plus_the_horn_offset(self) -> None:
        rig = make_rig(None, 1, truth=_offsets_only())
        joints = rig.servo_map.joints
        for q_goal in (rig.q_home, rig.q_home + [0.2, -0.1, 0.15, 0.1]):
            rig.arm.move_to(q_goal)
            read, true = rig.arm.read_positions(), rig.arm.q_true
            for j, r, t in zip(joints, read, true, strict=True):
                assert j.rad_to_ticks(r) - j.rad_to_ticks(t) == OFFSETS[j.name]
            np.testing.assert_allclose(read, q_goal, atol=0.011)  # arrived, as it reads
        g = rig.servo_map.gripper
        pos = rig.arm.status().servos[-1].position
        assert g.rad_to_ticks(pos) - g.opening_to_ticks(rig.arm.opening) == OFFSETS["gripper"]

    @pytest.mark.realtime
    def test_hil_servos_report_over_the_sdk_the_true_ticks_plus_the_offset(self) -> None:
        """The driver reads Present Position through dynamixel-sdk on the pty."""
        with make_hil_rig(None, 1, truth=_offsets_only(), latency_ms=100.0) as rig:
            joints = rig.servo_map.joints
            q = rig.q_home + [0.15, -0.1, 0.1, 0.1]
            rig.arm.move_to(q, timeout=10.0)
            time.sleep(0.05)
            ticks = rig.arm.present_ticks()
            true = rig.joints.joint_angles()
            for j, t in zip(joints, true, strict=True):
                assert ticks[j.id] - j.rad_to_ticks(t) == OFFSETS[j.name]
            g = rig.servo_map.gripper
            true_open = rig.joints.servo_map.gripper.ticks_to_opening(ticks[g.id])
            assert true_open == pytest.approx(rig.joints.opening, abs=1e-3)
            assert ticks[g.id] - g.opening_to_ticks(true_open) == OFFSETS["gripper"]

    def test_a_sim_joint_stalls_at_its_hard_stop(self) -> None:
        sm = load_servo_map(ARM4)
        waist = sm.joints[0]
        stop = waist.rad_to_ticks(0.3)
        truth = Truth("stops", (ServoTruth("waist", 10, (200, stop)),))
        rig = make_rig(None, 1, truth=truth)
        q = rig.q_home.copy()
        q[0] = 0.5
        with pytest.raises(MotionTimeoutError):
            rig.arm.move_to(q, timeout=3.0)
        assert waist.rad_to_ticks(rig.arm.read_positions()[0]) == stop

    def test_an_emulated_servo_stalls_at_its_hard_stop(self) -> None:
        clock = SimClock()
        emu = ServoBusEmulator(load_servo_map(ARM4), clock=clock, transport="local")
        emu.set_travel(1, (1900, 2100))
        s = emu.servos[1]
        s.write("torque_enable", 1)
        s.write("goal_position", 2600)
        clock.sleep(3.0)
        assert s.read("present_position") == 2100 and s.read("present_load") > 0

    def test_the_random_draw_stays_in_its_ranges_and_repeats_per_seed(self) -> None:
        sm = load_servo_map(ARM4)
        cam = load_camera(sim_camera_path())
        for seed in range(40):
            t = random_truth(np.random.default_rng(seed), sm)
            assert t == random_truth(np.random.default_rng(seed), sm)
            assert len(servo_truths(t, sm)) == len(sm.servos)
            assert all(abs(s.offset_ticks) <= RANDOM_OFFSET_TICKS for s in t.servos)
            c = t.camera
            assert max(abs(c.fx_percent), abs(c.fy_percent)) <= RANDOM_FOCAL_PERCENT
            assert abs(c.dk1) <= RANDOM_K1
            assert np.linalg.norm(t.mount.translation_mm) <= RANDOM_MOUNT_MM + 1e-9
            assert np.linalg.norm(t.mount.rotation_deg) <= RANDOM_MOUNT_DEG + 1e-9
            true_camera(t, cam)  # a valid camera
            h = horn_truth(t, sm)  # hard stops past the nominal limits, in true angle
            lo, hi = RANDOM_STOP_BEYOND_RAD
            for beyond in (sm.lower - h.lower, h.upper - sm.upper):
                assert np.all((beyond > lo - TICK) & (beyond < hi + TICK))
        scene = load_scene(data_path("sim", "default.toml"))
        assert rig_truth("random", scene, None, 5) == rig_truth("random", scene, None, 5)
        assert rig_truth("random", scene, None, 5) != rig_truth("random", scene, None, 6)


# -- edge: bad files -------------------------------------------------------------------------


BAD = [
    ("[servo.waist]\noffset_tick = 3\n", "servo.waist.offset_tick", "did you mean 'offset_ticks'"),
    ("[camera]\nfx_percent = 'two'\n", "camera.fx_percent", "expected a number"),
    ("[servo.waist]\noffset_ticks = 2.5\n", "servo.waist.offset_ticks", "expected an integer"),
    ("[camera]\ndk1 = nan\n", "camera.dk1", "finite"),
    ("[servo.elbow]\noffset_ticks = 5000\n", "servo.elbow.offset_ticks", "5000"),
    ("[mount]\nrotation_deg = [1, 2]\n", "mount.rotation_deg", "3 values"),
    ("[lens]\nk1 = 0.1\n", "lens", "unknown table"),
    ("[servo.waist]\nrange_ticks = [3000, 100]\n", "servo.waist.range_ticks", "low < high"),
]
BAD_FOR_THE_ARM = [
    ("[servo.wrist]\noffset_ticks = 3\n", "servo.wrist", "no servo with name 'wrist'"),
    ("[servo.9]\noffset_ticks = 3\n", "servo.9", "no servo with ID '9'"),
    ("[servo.waist]\noffset_ticks = 3000\n", "servo.waist.offset_ticks", "outside the encoder"),
    ("[servo.1]\n[servo.waist]\n", "servo.waist", "given twice"),
    ("[servo.waist]\nrange_ticks = [2500, 3000]\n", "servo.waist.range_ticks", "zero"),
]


class TestEdge:
    @pytest.mark.parametrize("text, key, words", BAD)
    def test_a_bad_file_is_refused_naming_file_and_key(self, tmp_path, text, key, words) -> None:
        p = _file(tmp_path, text)
        with pytest.raises(ConfigError) as e:
            load_truth(p)
        assert e.value.path == str(p) and e.value.key == key and words in str(e.value)

    @pytest.mark.parametrize("text, key, words", BAD_FOR_THE_ARM)
    def test_a_file_that_does_not_fit_the_arm_is_refused(self, tmp_path, text, key, words) -> None:
        p = _file(tmp_path, text)
        truth = load_truth(p)  # the file alone is fine
        with pytest.raises(ConfigError) as e:
            servo_truths(truth, load_servo_map(ARM4))
        assert e.value.path == str(p) and e.value.key == key and words in str(e.value)

    @pytest.mark.parametrize("backend", ["--sim", "--hil"])
    def test_run_refuses_a_bad_truth_before_any_rig_opens(
        self, tmp_path, backend, capsys, monkeypatch
    ) -> None:
        import picker.rigs.hil
        import picker.rigs.sim

        def never(*a, **k):
            raise AssertionError("a rig was opened")

        monkeypatch.setattr(picker.rigs.sim, "make_rig", never)
        monkeypatch.setattr(picker.rigs.hil, "make_hil_rig", never)
        p = _file(tmp_path, "[servo.wrist]\noffset_ticks = 3\n")
        report = str(tmp_path / "r.json")
        assert main(["run", backend, "--truth", str(p), "--report", report]) == 2
        err = capsys.readouterr().err
        assert f"error: {p}: servo.wrist: no servo with name 'wrist'" in err
        assert main(["run", backend, "--truth", str(tmp_path / "no.toml"), "--report", report]) == 2
        assert "truth file not found" in capsys.readouterr().err

    def test_truth_is_refused_on_the_real_arm(self, capsys) -> None:
        code = main(["run", "--port", "/dev/ttyNOPE", "--intrinsics", str(sim_camera_path()),
                     "--truth", str(WORN)])  # fmt: skip
        assert code == 2 and "--truth builds simulated hardware" in capsys.readouterr().err

    def test_a_lens_truth_that_makes_no_camera_is_refused(self) -> None:
        bad = Truth("t.toml", camera=CameraTruth(cx_px=-400.0))  # off the image
        with pytest.raises(ConfigError, match="t.toml: camera: the true camera is not valid"):
            true_camera(bad, load_camera(sim_camera_path()))
