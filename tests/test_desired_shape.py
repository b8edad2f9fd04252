"""s* with the shape the arm can show (picker.visual_servo.desired.with_shape_the_arm_can_show):
the part of the error no joint motion changes, taken from the image, shrunk by its noise."""

from __future__ import annotations

import numpy as np
import pytest

from picker.bench.align import bench_trial
from picker.bench.trials import align_config
from picker.camera import CameraModel
from picker.visual_servo.depth import square_depths
from picker.visual_servo.desired import DesiredFeatures, with_shape_the_arm_can_show
from picker.visual_servo.features import normalized_from_pixels
from picker.visual_servo.interaction import estimate_interaction

CAM = CameraModel(
    np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
    np.array([0.05, -0.1, 0.0, 0.0, 0.0]),
    640,
    480,
)
SQUARE = np.array([[-0.04, -0.04], [0.04, -0.04], [0.04, 0.04], [-0.04, 0.04]])


def _desired(xy: np.ndarray) -> DesiredFeatures:
    px = CAM.project(np.c_[xy, np.ones(4)])
    return DesiredFeatures(px, xy.copy(), np.full(4, 0.24), np.zeros(4), np.eye(4))


def _px(xy: np.ndarray) -> np.ndarray:
    return CAM.project(np.c_[xy, np.ones(len(xy))])


def _jacobian(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(8, 4))  # 4 joints' image motions


def _split(J: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``v`` (8,) into its parts in and orthogonal to the range of ``J``."""
    P = J @ np.linalg.pinv(J)
    return P @ v, v - P @ v


def test_a_noiseless_image_gives_exactly_the_unreachable_part() -> None:
    """Reference: s* off from what the arm shows by r (in range(J)) + u (orthogonal): with
    noiseless frames s*' = s* + u, so the error left is r, all of it reachable."""
    J = _jacobian()
    rng = np.random.default_rng(1)
    r, _ = _split(J, rng.normal(0, 2e-3, 8))
    _, u = _split(J, rng.normal(0, 1e-3, 8))
    d = _desired(SQUARE)
    seen = SQUARE + (r + u).reshape(4, 2)
    out = with_shape_the_arm_can_show(d, CAM, J, [_px(seen)] * 3)
    np.testing.assert_allclose(out.xy - d.xy, u.reshape(4, 2), atol=1e-9)
    np.testing.assert_allclose(out.pixels_px, _px(out.xy), atol=1e-9)
    left = (seen - out.xy).reshape(-1)
    np.testing.assert_allclose(left, r, atol=1e-9)  # reachable: J dq cancels it
    np.testing.assert_array_equal(out.Z, d.Z)


def test_a_shape_the_arm_shows_is_a_fixed_point() -> None:
    """The image showing s* itself, or s* moved along the arm's own image motions: s*
    unchanged (its centre, depth and rotation are the models')."""
    J = _jacobian()
    d = _desired(SQUARE)
    np.testing.assert_allclose(with_shape_the_arm_can_show(d, CAM, J, [d.pixels_px] * 4).xy, d.xy)
    moved = SQUARE + (J @ np.array([0.01, -0.02, 0.005, 0.0])).reshape(4, 2)
    out = with_shape_the_arm_can_show(d, CAM, J, [_px(moved)] * 4)
    np.testing.assert_allclose(out.xy, d.xy, atol=1e-12)


def test_noise_alone_is_not_taken_as_a_shape() -> None:
    """Frames of s* with 0.3 px noise and nothing unreachable: shrunk to (almost) nothing,
    where the plain mean would keep 0.3 / sqrt(n) px of noise in s*."""
    J = _jacobian()
    d = _desired(SQUARE)
    rng = np.random.default_rng(2)
    moved = []
    for _ in range(40):
        trial = [d.pixels_px + rng.normal(0, 0.3, (4, 2)) for _ in range(8)]
        out = with_shape_the_arm_can_show(d, CAM, J, trial)
        moved.append(np.sqrt(np.mean(np.sum((out.pixels_px - d.pixels_px) ** 2, axis=1))))
    plain = 0.3 / np.sqrt(8)  # RMS of the unreachable half of an 8-frame mean's noise
    assert np.median(moved) < 0.5 * plain
    # ... while a 1 px unreachable shape under the same noise is kept (nearly) whole
    _, u = _split(J, rng.normal(size=8))
    u *= (1.0 / 600) * 2 / np.linalg.norm(u)  # 1 px RMS per corner
    seen = [_px(SQUARE + u.reshape(4, 2)) + rng.normal(0, 0.3, (4, 2)) for _ in range(8)]
    out = with_shape_the_arm_can_show(d, CAM, J, seen)
    got = np.sqrt(np.mean(np.sum((out.pixels_px - d.pixels_px) ** 2, axis=1)))
    assert got == pytest.approx(1.0, abs=0.2)


def test_fewer_than_two_frames_keep_s_star() -> None:
    d = _desired(SQUARE)
    assert with_shape_the_arm_can_show(d, CAM, _jacobian(), [d.pixels_px + 3.0]) is d


@pytest.mark.parametrize(("arm", "seed"), [("arm4", 28), ("arm5", 1)])
def test_the_aligner_changes_only_what_the_arm_cannot(arm: str, seed: int) -> None:
    """A bench align trial: on arm4 (no wrist roll) the final s* differs from the models'
    by a shape no joint motion makes at the arm's final pose (seed 28: 0.46 px of its 0.51
    px final error against the models' s* was of that part); on arm5 s* is the models',
    on a yaw-free plan too (seed 1: a block near the base)."""
    tr = bench_trial(seed, arm, align_config())
    r, rig = tr.result, tr.rig
    try:
        assert r.converged, r.reason
        assert r.s_star_modelled_px is not None
        if arm == "arm5":
            np.testing.assert_array_equal(r.s_star_px, r.s_star_modelled_px)
            return
        cam = rig.camera_model
        xy_final = normalized_from_pixels(cam, r.s_star_px)
        xy_model = normalized_from_pixels(cam, r.s_star_modelled_px)
        shift = (xy_final - xy_model).reshape(-1)
        assert np.linalg.norm(shift) * cam.K[0, 0] > 0.3  # it did take a shape
        seen = normalized_from_pixels(cam, r.steps[-1].features_px)
        Z = np.full(4, float(np.mean(square_depths(seen, align_config().square_side))))
        L = estimate_interaction("mean", seen, Z, xy_final, Z)
        J = L @ rig.model.jacobian(rig.arm.read_positions(), "camera", "local")
        reach, _ = _split(J, shift)
        # the shape came from poses a few ticks apart: almost none of it is reachable
        assert np.linalg.norm(reach) < 0.05 * np.linalg.norm(shift)
        assert tr.true_final_rms_px < tr.true_final_rms_modelled_px - 0.1
        assert tr.true_final_rms_px < 0.35
    finally:
        rig.close()


def test_a_knock_off_the_fine_phase_gives_back_the_models_s_star() -> None:
    """Knocked off (the error over fine_exit_px), the shape taken from that fine phase's
    frames goes with them: the servo phase and the next fine phase start from the models'
    s*, so the next shape step is not taken on top of the last."""
    from dataclasses import replace

    from picker.rigs.checks import rig_parts
    from picker.rigs.open import open_sim_rig
    from picker.visual_servo.align import Aligner

    with open_sim_rig(rig_parts("sim", None, 3)) as rig:
        aligner = Aligner.from_rig(rig, align_config(rig.scene))
        assert aligner.start(rig.camera.read()) is None
        lp = aligner._loop
        assert lp is not None
        modelled = lp.desired
        lp.modelled = modelled
        lp.desired = replace(modelled, pixels_px=modelled.pixels_px + 0.3)  # a shape taken
        meas = lp.square.corners_px
        lp.fine, lp.replanned, lp.fine_rest = True, True, [meas] * 6
        xy = normalized_from_pixels(aligner.camera_model, meas)
        aligner._command(lp, xy, meas, 30.0, rig.arm.read_positions(), still=False)
        assert not lp.fine and lp.fine_rest == []
        assert lp.desired is modelled and lp.modelled is None
