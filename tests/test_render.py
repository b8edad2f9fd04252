"""Renderer: fiducial centroids against ground truth, distortion, occlusion, determinism."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from picker.camera import sim_camera
from picker.geometry import inv_T, transform_points
from picker.paths import data_path
from picker.poses import camera_down
from picker.rigs.sim import make_rig
from picker.sim.render import Lighting, Renderer
from picker.sim.scene import load_scene
from picker.sim.world import block_pose, make_world


def red_blobs(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Binary-threshold red blobs (both hue bands): centroids (N x 2) and stats."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    mask = ((hsv[..., 0] < 8) | (hsv[..., 0] > 172)) & (hsv[..., 1] > 120) & (hsv[..., 2] > 60)
    _, _, stats, cent = cv2.connectedComponentsWithStats(mask.astype(np.uint8))
    return cent[1:], stats[1:]


def centroid_errors(image: np.ndarray, truth, size: tuple[int, int]) -> np.ndarray:
    cent, stats = red_blobs(image)
    errs = []
    for b in truth.blocks:
        for p, vis in zip(b.fiducials_px, b.fiducials_visible, strict=True):
            if not vis:
                continue
            i = int(np.argmin(np.linalg.norm(cent - p, axis=1)))
            x, y, w, h, _ = stats[i]
            if x == 0 or y == 0 or x + w >= size[0] or y + h >= size[1]:
                continue  # cut by the image border: its centroid is not the square's
            errs.append(cent[i] - p)
    return np.array(errs)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(sim_camera())


class TestSmoke:
    def test_frame_shape_and_truth(self) -> None:
        rig = make_rig(None, 1)
        frame, truth = rig.camera.read_with_truth()
        assert frame.image.shape == (480, 640, 3) and frame.image.dtype == np.uint8
        assert len(truth.blocks) == len(rig.world.blocks) >= 3
        assert truth.in_view(), "the survey pose must see blocks"
        for b in truth.in_view():
            x0, y0, x1, y1 = b.box_px
            assert 0 <= x0 < x1 <= 639 and 0 <= y0 < y1 <= 479
            assert b.label in rig.scene.classes


class TestAccuracy:
    def test_fiducial_centroids_within_0p2_px_rms(self) -> None:
        """Thresholded blob centroids vs projected centres, with noise, blur and lighting."""
        errs = []
        for seed in range(8):
            rig = make_rig(None, seed)
            rng = np.random.default_rng(seed)
            q = rig.model.clamp(rig.q_survey + rng.normal(0, 0.05, rig.q_survey.shape))
            T = rig.model.fk(q, "camera")
            img, truth = rig.camera.renderer.render(
                rig.world, T, Lighting.sample(rig.scene.lighting, rng)
            )
            errs.append(centroid_errors(img, truth, (640, 480)))
        e = np.vstack(errs)
        assert len(e) > 80
        rms = math.sqrt(float((e**2).sum(axis=1).mean()))
        assert rms <= 0.2, f"centroid RMS {rms:.3f} px"
        assert np.abs(e.mean(axis=0)).max() < 0.05  # no systematic shift

    def test_truth_is_the_distorted_projection(self, renderer: Renderer) -> None:
        """Ground truth equals cv2.projectPoints of the fiducial centres (distortion included)."""
        rig = make_rig(None, 2)
        T = rig.model.fk(rig.q_survey, "camera")
        truth = renderer.truth(rig.world, T)
        cam = renderer.camera
        for b, blk in zip(truth.blocks, rig.world.blocks, strict=True):
            P_w = transform_points(blk.T_world_block, blk.fiducials_block)
            T_cw = inv_T(T)
            rvec, _ = cv2.Rodrigues(T_cw[:3, :3])
            ref, _ = cv2.projectPoints(P_w, rvec, T_cw[:3, 3], cam.K, cam.dist)
            np.testing.assert_allclose(b.fiducials_px, ref.reshape(-1, 2), atol=1e-4)  # cv2 rounds

    def test_off_axis_blob_lands_where_distortion_says(self, renderer: Renderer) -> None:
        """A block near the image corner: distortion moves it tens of pixels; centroids follow."""
        world = make_world(load_scene(data_path("sim", "default.toml")), 0)
        world.blocks = world.blocks[:1]
        world.blocks[0].T_world_block = block_pose(0.245, -0.075, 0.3, 0.03)
        T = camera_down(0.2, 0.0, 0.25)
        img, truth = renderer.render(world, T, Lighting())
        b = truth.blocks[0]
        undist = renderer.camera.undistorted().project(
            transform_points(b.T_camera_block, world.blocks[0].fiducials_block)
        )
        assert (
            np.linalg.norm(undist - b.fiducials_px, axis=1).max() > 2.5
        )  # distortion matters here
        e = centroid_errors(img, truth, (640, 480))
        assert len(e) == 4 and np.abs(e).max() < 0.2


class TestOcclusion:
    def test_nearer_block_hides_fiducial(self, renderer: Renderer) -> None:
        world = make_world(load_scene(data_path("sim", "default.toml")), 0)
        world.blocks = world.blocks[:2]
        far, near = world.blocks
        far.T_world_block = block_pose(0.2, 0.0, 0.0, 0.03)
        # a block held 6 cm above the other's corner fiducial covers it in the image
        near.T_world_block = block_pose(0.2 + far.fiducial_offset, far.fiducial_offset, 0.0, 0.09)
        T = camera_down(0.2, 0.0, 0.25)
        img, truth = renderer.render(world, T, Lighting())
        vis = truth.blocks[0].fiducials_visible
        assert not vis[0] and vis[1:].all()
        u, v = np.round(truth.blocks[0].fiducials_px[0]).astype(int)
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        assert not (hsv[v, u, 0] < 8 or hsv[v, u, 0] > 172) or hsv[v, u, 1] < 120  # not red there
        u, v = np.round(truth.blocks[0].fiducials_px[2]).astype(int)
        assert img[v, u, 2] > 150 and img[v, u, 1] < 80  # the uncovered one is red

    def test_fiducial_outside_image_not_visible(self, renderer: Renderer) -> None:
        world = make_world(load_scene(data_path("sim", "default.toml")), 0)
        world.blocks = world.blocks[:1]
        world.blocks[0].T_world_block = block_pose(0.2, 0.0, 0.0, 0.03)
        truth = renderer.truth(world, camera_down(0.2, 0.11, 0.25))  # block at the image's edge
        vis = truth.blocks[0].fiducials_visible
        assert 0 < vis.sum() < 4


class TestLightingAndDeterminism:
    def test_same_seed_same_frame(self) -> None:
        a = make_rig(None, 5).camera.read().image
        b = make_rig(None, 5).camera.read().image
        np.testing.assert_array_equal(a, b)

    def test_lighting_changes_image_not_geometry(self, renderer: Renderer) -> None:
        rig = make_rig(None, 3)
        T = rig.model.fk(rig.q_survey, "camera")
        dark, t1 = renderer.render(rig.world, T, Lighting(gain_bgr=(0.7, 0.7, 0.7)))
        bright, t2 = renderer.render(
            rig.world, T, Lighting(gain_bgr=(1.2, 1.1, 1.0), gradient=0.3, noise_sigma=2)
        )
        assert bright.mean() > dark.mean() * 1.3
        np.testing.assert_array_equal(t1.blocks[0].fiducials_px, t2.blocks[0].fiducials_px)

    def test_noise_has_requested_sigma(self, renderer: Renderer) -> None:
        rig = make_rig(None, 3)
        T = rig.model.fk(rig.q_survey, "camera")
        clean, _ = renderer.render(rig.world, T, Lighting())
        noisy, _ = renderer.render(rig.world, T, Lighting(noise_sigma=3.0, seed=7))
        d = noisy.astype(float) - clean.astype(float)
        assert abs(d.std() - 3.0) < 0.3 and abs(d.mean()) < 0.2
