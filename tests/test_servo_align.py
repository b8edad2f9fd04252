"""Closed-loop alignment on the simulated arm: s* planning, convergence, teaching, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.bench.trials import BENCH_PERTURBATION, align_config, run_trial
from picker.cli import main
from picker.errors import ConfigError
from picker.fiducials import order_corners
from picker.geometry import inv_T, transform_points
from picker.rigs.sim import make_rig
from picker.visual_servo.align import AlignConfig, Aligner, AlignOutcome
from picker.visual_servo.depth import square_object_points
from picker.visual_servo.desired import desired_features
from picker.visual_servo.teach import load_taught

SIDE = 0.021  # fiducial centre to centre on the default blocks


@pytest.fixture(scope="module")
def inset_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default scene with fiducials 2.5 mm in from the edges: a 19 mm square."""
    from picker.paths import default_scene_path

    text = default_scene_path().read_text()
    assert "fiducial_inset = 0.0015" in text
    path = tmp_path_factory.mktemp("scene") / "inset.toml"
    path.write_text(text.replace("fiducial_inset = 0.0015", "fiducial_inset = 0.0025"))
    return path


class TestSquareSideFromTheScene:
    """The loop's fiducial square comes from the scene, never from a default."""

    def test_no_default_square(self) -> None:
        """AlignConfig() assumed the default scene's 30 mm blocks; now the caller says."""
        with pytest.raises(TypeError, match="square_side"):
            AlignConfig()  # type: ignore[call-arg]
        assert AlignConfig(square_side=0.019).square_side == 0.019
        rig = make_rig(None, 0)
        with pytest.raises(TypeError, match="config"):
            Aligner.from_rig(rig)  # type: ignore[call-arg]

    def test_align_config_reads_the_scene(self, inset_scene: Path) -> None:
        assert align_config().square_side == pytest.approx(SIDE, abs=1e-12)
        assert align_config(inset_scene).square_side == pytest.approx(0.019, abs=1e-12)
        assert align_config(inset_scene, law="pbvs").law == "pbvs"

    def test_a_config_for_other_blocks_is_refused(self, inset_scene: Path) -> None:
        """Before, run_trial replaced the caller's square side silently."""
        with pytest.raises(ValueError, match="not the scene's fiducial square"):
            run_trial(0, scene=inset_scene, config=align_config())


class TestDesiredFeatures:
    @pytest.mark.parametrize("arm", ["arm4", "arm5"])
    def test_centred_square_seen_from_above(self, arm: str) -> None:
        rig = make_rig(None, 0, arm=arm)
        block = rig.world.blocks[0]
        # the square's true pose, corners in screen-CCW order as the tracker gives them
        T_cam = rig.model.fk(rig.q_survey, "camera")
        T_c_sq = inv_T(T_cam) @ block.T_world_block
        d = desired_features(rig.model, rig.camera.model, rig.q_survey, T_c_sq, SIDE, 0.2)
        assert np.all(np.isfinite(d.pixels_px))
        np.testing.assert_allclose(d.Z, 0.2, atol=2e-3)  # 20 cm above the face, looking down
        side_px = np.linalg.norm(np.diff(d.pixels_px, axis=0, append=d.pixels_px[:1]), axis=1)
        np.testing.assert_allclose(side_px, rig.camera.model.fx * SIDE / 0.2, rtol=0.03)
        T_cstar = rig.model.fk(d.q, "camera")
        assert T_cstar[2, 2] < -0.999  # optical axis down
        # room left at every joint limit for the real arm's calibration errors
        assert np.all(d.q >= rig.model.lower + 0.05) and np.all(d.q <= rig.model.upper - 0.05)
        centre = transform_points(inv_T(T_cstar), block.T_world_block[:3, 3][None])[0]
        assert math.hypot(centre[0], centre[1]) < 1e-3  # over the block's centre

    def test_arm4_cannot_roll_arm5_can(self) -> None:
        """A block turned 30 deg from radial: arm5 turns its camera to the edges, arm4 can't."""
        from picker.sim.world import block_pose

        angles = {}
        for arm in ("arm4", "arm5"):
            rig = make_rig(None, 0, arm=arm)
            b = rig.world.blocks[0]
            b.T_world_block = block_pose(0.2, 0.0, math.radians(30), 0.03)
            T_c_sq = inv_T(rig.model.fk(rig.q_survey, "camera")) @ b.T_world_block
            d = desired_features(rig.model, rig.camera.model, rig.q_survey, T_c_sq, SIDE, 0.2)
            edge = d.pixels_px[1] - d.pixels_px[0]
            angles[arm] = math.degrees(math.atan2(edge[0], edge[1])) % 90
        assert min(angles["arm5"], 90 - angles["arm5"]) < 0.5  # square upright in the image
        assert min(abs(angles["arm4"] - 30), abs(angles["arm4"] - 60)) < 1.0  # stays turned


@pytest.mark.parametrize("arm", ["arm4", "arm5"])
def test_closed_loop_converges(arm: str) -> None:
    tr = run_trial(3, arm=arm, config=align_config())
    r = tr.result
    assert r.converged, r.reason
    assert r.final_error_px <= 0.5
    assert tr.true_final_rms_px <= 0.5  # truly aligned, not just measured so
    assert r.duration_s < 10.0
    e = np.array([s.error_rms_px for s in r.steps])
    assert e[0] > 5 * e[-1]  # it did move the features


def test_converges_with_noise_and_perturbed_models() -> None:
    tr = run_trial(1, arm="arm5", noise_px=0.3, perturbation=BENCH_PERTURBATION, start_jitter=0.08)
    assert tr.result.converged, tr.result.reason
    assert tr.true_final_rms_px <= 0.5


def test_covered_block_is_reported_lost() -> None:
    """A grey card slid over one fiducial mid-run: the loop says which corner went missing."""

    def cover(frame, rig) -> None:
        if frame.index >= 10:
            truth = rig.camera.last_truth
            u, v = truth.blocks[chosen[0]].fiducials_px[0]
            cv2.rectangle(
                frame.image,
                (int(u) - 20, int(v) - 20),
                (int(u) + 20, int(v) + 20),
                (128, 128, 128),
                -1,
            )

    chosen = [0]

    def pick_first(frame, rig) -> None:
        if frame.index == 0:
            truth = rig.camera.last_truth
            c = np.array([rig.camera.model.cx, rig.camera.model.cy])
            chosen[0] = int(
                np.argmin(
                    [
                        np.linalg.norm(b.fiducials_px.mean(0) - c) if b.box_px else 1e9
                        for b in truth.blocks
                    ]
                )
            )
        cover(frame, rig)

    tr = run_trial(3, arm="arm4", on_frame=pick_first)
    assert tr.result.outcome is AlignOutcome.LOST
    assert tr.result.reason.startswith("corners [")


class TestTeach:
    def test_taught_s_star_round_trip(self, tmp_path: Path, capsys) -> None:
        out = tmp_path / "s.json"
        assert main(["servo", "teach", "--sim", "--seed", "3", "--out", str(out)]) == 0
        px = load_taught(out)
        np.testing.assert_array_equal(order_corners(px), px)  # canonical corner order
        assert np.ptp(px[:, 0]) > 40  # a real square, not a point
        fig = tmp_path / "a.png"
        code = main(
            [
                "servo",
                "align",
                "--sim",
                "--seed",
                "3",
                "--desired",
                str(out),
                "--out",
                str(fig),
                "--json",
            ]
        )
        r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert code == 0 and r["converged"] and r["true_final_rms_px"] <= 0.5
        assert cv2.imread(str(fig)).shape == (480, 1280, 3)

    @pytest.mark.parametrize("text", ["{", '{"s_star_px": [[1, 2], [3, 4]]}', '{"other": 1}'])
    def test_bad_taught_file(self, tmp_path: Path, text: str) -> None:
        p = tmp_path / "s.json"
        p.write_text(text)
        with pytest.raises(ConfigError) as e:
            load_taught(p)
        assert str(p) in str(e.value)


def test_align_needs_sim(capsys) -> None:
    """The message says where the real arm aligns (it said a camera driver was missing,
    though picker run --port drives the real camera)."""
    assert main(["servo", "align"]) == 2
    err = capsys.readouterr().err
    assert "--sim" in err and "picker run --port" in err
    assert "not built" not in err


def test_bench_loop_json(capsys) -> None:
    assert main(["bench", "loop", "--trials", "1", "--seed", "3"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["cycles"] > 10 and 0 < r["cycle_ms_median"] <= r["cycle_ms_p99"]


def test_square_object_points_match_block_fiducials() -> None:
    rig = make_rig(None, 0)
    np.testing.assert_allclose(
        square_object_points(SIDE), rig.world.blocks[0].fiducials_block, atol=1e-12
    )


def test_with_rotation_of_takes_only_the_in_plane_angle() -> None:
    from picker.visual_servo.desired import DesiredFeatures, with_rotation_of

    rig = make_rig(None, 0)
    cam = rig.camera.model
    square = np.array([[300.0, 200.0], [300.0, 272.0], [372.0, 272.0], [372.0, 200.0]])
    d = DesiredFeatures(
        square, cam.normalize(square), np.full(4, 0.2), np.zeros(4), np.eye(4), True
    )
    c = square.mean(axis=0)
    th = math.radians(3.0)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    seen = (square - c) @ R.T * 1.02 + c + [5.0, -4.0]  # turned, a little larger, shifted
    out = with_rotation_of(d, cam, seen)
    np.testing.assert_allclose(out.pixels_px.mean(axis=0), c, atol=1e-9)  # centre kept
    np.testing.assert_allclose(
        np.linalg.norm(out.pixels_px - c, axis=1), np.linalg.norm(square - c, axis=1), atol=1e-9
    )  # size kept
    a = out.pixels_px[3] - out.pixels_px[0]
    assert math.degrees(math.atan2(a[1], a[0])) == pytest.approx(3.0, abs=1e-6)  # turned as seen


@pytest.mark.parametrize("rolls", [True, False])
def test_plan_follows_the_wrist_roll(monkeypatch: pytest.MonkeyPatch, rolls: bool) -> None:
    """s* is planned yaw-free exactly when the model has no wrist roll (ArmModel's own
    answer, not a joint count): arm5 told it has none plans as a 4-joint arm does."""
    from picker.kinematics import ArmModel
    from picker.visual_servo.features import normalized_from_pixels

    rig = make_rig(None, 0, arm="arm5")
    assert rig.model.has_wrist_roll
    aligner = Aligner.from_rig(rig, align_config())
    # only this rig's model answers otherwise (the scene's reach check asks arm4's too)
    told = type("Told", (ArmModel,), {"has_wrist_roll": property(lambda self: rolls)})
    monkeypatch.setattr(aligner.model, "__class__", told)
    square = aligner.acquire(rig.camera.read())
    xy = normalized_from_pixels(rig.camera_model, square.corners_px)
    plan = aligner.plan(xy, rig.arm.read_positions())
    assert plan.yaw_free is (not rolls)
