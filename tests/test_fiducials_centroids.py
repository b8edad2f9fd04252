"""Distortion-corrected fiducial centroids: the image of the centre, not the pixel centroid."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from picker.camera import CameraModel, sim_camera
from picker.fiducials import FiducialConfig, extract, extract_blobs, find_squares, load_config
from picker.fiducials.centroids import undistort_centroids
from picker.paths import data_path, default_scene_path
from picker.poses import camera_down
from picker.sim.render import Lighting, Renderer
from picker.sim.scene import load_scene
from picker.sim.world import World, block_pose, make_world

TAPE_BGR = np.array([25.0, 20.0, 200.0])
GREY_BGR = np.array([200.0, 205.0, 210.0])


@pytest.fixture(scope="module")
def cfg() -> FiducialConfig:
    return load_config()


@pytest.fixture(scope="module")
def cam() -> CameraModel:
    return sim_camera()


def nearest_errors(blobs, true_px: np.ndarray) -> np.ndarray:
    """Distance from each true centre to the nearest blob centroid [px]."""
    P = np.array([b.centroid_px for b in blobs]).reshape(-1, 2)
    return np.linalg.norm(P[:, None] - true_px[None], axis=-1).min(axis=0)


def squares_on_normalized_plane(
    cam: CameraModel, centres_px: list[tuple[float, float]], side_px: float, sub: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """An image of squares that are axis-aligned on the *normalized* plane (fiducials seen
    straight on, side ``side_px`` at the focal length), rendered by area coverage: a
    pixel's coverage is the fraction of its sub x sub samples whose undistorted position
    lies inside a square. Returns the BGR image and the squares' true centres' images
    (N x 2 pixels) for centres placed near ``centres_px``."""
    img = np.empty((cam.height, cam.width, 3))
    img[:] = GREY_BGR
    truths = []
    half_n = 0.5 * side_px / cam.fx
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    for centre in centres_px:
        c_n = cam.normalize(np.array(centre, float))
        true_px = cam.project(np.array([c_n[0], c_n[1], 1.0]))
        truths.append(true_px)
        x0, y0 = (int(v) for v in np.floor(true_px - side_px))
        n = int(2 * side_px)
        assert x0 >= 0 and y0 >= 0 and x0 + n <= cam.width and y0 + n <= cam.height
        us = (x0 + np.arange(n)[:, None] + offs[None, :]).ravel()
        vs = (y0 + np.arange(n)[:, None] + offs[None, :]).ravel()
        xy = cam.normalize(np.stack(np.meshgrid(us, vs), axis=-1))
        inside = (np.abs(xy[..., 0] - c_n[0]) <= half_n) & (np.abs(xy[..., 1] - c_n[1]) <= half_n)
        cover = inside.reshape(n, sub, n, sub).mean(axis=(1, 3))[..., None]
        img[y0 : y0 + n, x0 : x0 + n] = (
            cover * TAPE_BGR + (1 - cover) * img[y0 : y0 + n, x0 : x0 + n]
        )
    return np.round(img).astype(np.uint8), np.array(truths)


def square_on_normalized_plane(
    cam: CameraModel, centre_px: tuple[float, float], side_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """One square (see :func:`squares_on_normalized_plane`); its true centre's image (2,)."""
    img, truths = squares_on_normalized_plane(cam, [centre_px], side_px)
    return img, truths[0]


class TestUndistortedCentroid:
    @pytest.mark.parametrize("centre_px", [(560.0, 420.0), (70.0, 60.0), (600.0, 240.0)])
    def test_square_near_border_is_centred(self, cfg, cam, centre_px) -> None:
        """A 40 px square near the border: the pixel centroid is off by 0.3-0.9 px, the
        camera-aware one by under 0.03 px (the coverage sampling's own error)."""
        img, true_px = square_on_normalized_plane(cam, centre_px, 40.0)
        plain = nearest_errors(extract_blobs(img, cfg), true_px[None])[0]
        fixed = nearest_errors(extract_blobs(img, cfg, camera=cam), true_px[None])[0]
        assert plain > 0.3, plain
        assert fixed < 0.03, fixed

    def test_square_at_centre_unchanged(self, cfg, cam) -> None:
        """Near the principal point the correction is small (0.01 px at r = 30 px, the size
        of the synthetic image's uint8 rounding) and does no harm."""
        img, true_px = square_on_normalized_plane(cam, (300.0, 200.0), 40.0)
        plain = extract_blobs(img, cfg)[0].centroid_px
        fixed = extract_blobs(img, cfg, camera=cam)[0].centroid_px
        assert np.linalg.norm(fixed - plain) < 0.02
        assert np.linalg.norm(fixed - true_px) < 0.03

    def test_rendered_fiducial_near_corner(self, cfg, cam) -> None:
        """Through the sim camera (k2 = -1.2111), a block 0.09 m below, one fiducial at
        r ~ 300 px: the pixel centroid is ~0.9 px off, the camera-aware one is not."""
        scene = load_scene(default_scene_path())
        world: World = make_world(scene, 0)
        world.blocks = world.blocks[:1]
        world.blocks[0].T_world_block = block_pose(0.2, 0.0, 0.0, scene.block_side)
        T = camera_down(0.22, 0.02, scene.block_side + 0.09)
        renderer = Renderer(cam)
        rng = np.random.default_rng(3)
        for lighting in [Lighting(), *(Lighting.sample(scene.lighting, rng) for _ in range(3))]:
            img, truth = renderer.render(world, T, lighting)
            true_px = truth.blocks[0].fiducials_px
            k = int(np.argmax(np.linalg.norm(true_px - [cam.cx, cam.cy], axis=1)))
            far = true_px[k : k + 1]
            assert far[0, 0] > 540 and far[0, 1] > 440  # near the bottom-right corner
            plain = nearest_errors(extract_blobs(img, cfg), far)[0]
            fixed = nearest_errors(extract_blobs(img, cfg, camera=cam), far)[0]
            assert plain > 0.6, plain
            assert fixed < 0.15, fixed

    def test_extract_corrects_the_block_square(self, cfg, cam) -> None:
        """A block's four fiducials in the bottom-right corner of the image: the square that
        extract() returns has its corners at the true centres' images."""
        centres = [(470.0, 330.0), (470.0, 430.0), (570.0, 430.0), (570.0, 330.0)]
        img, true_px = squares_on_normalized_plane(cam, centres, 28.0)
        plain = extract(img, cfg)
        fixed = extract(img, cfg, camera=cam)
        assert plain is not None and fixed is not None
        e_plain = np.linalg.norm(plain.corners_px - true_px, axis=1)  # both in centres' order
        e_fixed = np.linalg.norm(fixed.corners_px - true_px, axis=1)
        assert e_plain.max() > 0.3, e_plain
        assert e_fixed.max() < 0.03, e_fixed

    def test_no_distortion_no_change(self, cfg, cam) -> None:
        """A camera without distortion gives exactly the pixel centroids."""
        img, _ = square_on_normalized_plane(cam, (560.0, 420.0), 40.0)
        pinhole = cam.undistorted()
        a = extract_blobs(img, cfg)[0].centroid_px
        b = extract_blobs(img, cfg, camera=pinhole)[0].centroid_px
        np.testing.assert_array_equal(a, b)


class TestUndistortCentroids:
    def test_matches_mapping_every_pixel(self, cam) -> None:
        """The second-order formula against the brute-force definition: every pixel of a
        blob mapped through normalize(), weighted by its normalized-plane area, averaged,
        projected back. A 30 px square at r = 300 px (50 px ones differ by 0.03 px: the
        expansion's fourth-order terms)."""
        img, _ = square_on_normalized_plane(cam, (80.0, 420.0), 30.0)
        w = np.clip((img[..., 2].astype(float) - img[..., 1] - 5) / (180 - 5), 0, 1)
        m = cv2.moments(w.astype(np.float32))
        u0 = np.array([[m["m10"] / m["m00"], m["m01"] / m["m00"]]])
        S = np.array([[[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]]) / m["m00"]
        ys, xs = np.nonzero(w)
        uv = np.stack([xs, ys], axis=1).astype(float)
        xy = cam.normalize(uv)
        h = 1e-3  # area of a pixel on the normalized plane: 1 / det(d pixel / d xy)
        xd = cam.distort(xy + [h, 0]) - cam.distort(xy - [h, 0])
        yd = cam.distort(xy + [0, h]) - cam.distort(xy - [0, h])
        area = (2 * h) ** 2 / np.abs(xd[:, 0] * yd[:, 1] - xd[:, 1] * yd[:, 0])
        wt = w[ys, xs] * area
        c = (xy * wt[:, None]).sum(axis=0) / wt.sum()
        brute = cam.project(np.array([c[0], c[1], 1.0]))
        fast = undistort_centroids(u0, S, cam)[0]
        assert np.linalg.norm(u0[0] - brute) > 0.3  # a correction worth making
        assert np.linalg.norm(fast - brute) < 0.01

    def test_beyond_the_fold_keeps_pixel_centroid(self, cam) -> None:
        """Where the model stops being one-to-one (the extreme corners) there is no
        correction to make: the pixel centroid comes back unchanged."""
        u0 = np.array([[2.0, 2.0], [320.0, 240.0]])
        S = np.tile(np.diag([200.0, 200.0]), (2, 1, 1))
        out = undistort_centroids(u0, S, cam)
        np.testing.assert_array_equal(out[0], u0[0])
        assert 0 < np.linalg.norm(out[1] - u0[1]) < 0.05

    def test_empty(self, cam) -> None:
        assert undistort_centroids(np.zeros((0, 2)), np.zeros((0, 2, 2)), cam).shape == (0, 2)


def test_correction_grows_with_blob_size(cam) -> None:
    """The bias is second order: four times the covariance, four times the shift."""
    u0 = np.array([[560.0, 420.0]])
    small = undistort_centroids(u0, np.diag([20.0, 20.0])[None], cam) - u0
    large = undistort_centroids(u0, np.diag([80.0, 80.0])[None], cam) - u0
    assert np.linalg.norm(small) > 0.05
    np.testing.assert_allclose(large, 4 * small, rtol=1e-6)


class TestFindSquares:
    """One square finder, one policy: corners always corrected for the lens."""

    CENTRES = [(470.0, 330.0), (470.0, 430.0), (570.0, 430.0), (570.0, 330.0)]

    def test_corners_at_the_true_centres_images(self, cfg, cam) -> None:
        img, true_px = squares_on_normalized_plane(cam, self.CENTRES, 28.0)
        (sq,) = find_squares(img, cfg, cam)
        assert np.linalg.norm(sq.corners_px - true_px, axis=1).max() < 0.03
        plain = extract(img, cfg)
        assert plain is not None  # the uncorrected square is measurably elsewhere
        assert np.linalg.norm(plain.corners_px - true_px, axis=1).max() > 0.3

    def test_alignment_acquires_with_the_same_policy(self, cfg, cam) -> None:
        """The aligner's acquisition finds the survey's square (corrected), whatever its
        tracking setting: before, it took the uncorrected centroids (0.3+ px off here)."""
        from picker.interfaces import Frame
        from picker.kinematics import ArmModel
        from picker.visual_servo.align import AlignConfig, Aligner

        img, true_px = squares_on_normalized_plane(cam, self.CENTRES, 28.0)
        model = ArmModel(data_path("hardware", "arm4.urdf"))
        n = model.nq
        aligner = Aligner(
            None, None, None, model, cam,  # type: ignore[arg-type]  # acquire reads none
            max_velocity=np.ones(n), tick_rad=np.full(n, 1e-3), fiducials=cfg,
            config=AlignConfig(square_side=0.021, undistort_centroids=False),
        )  # fmt: skip
        sq = aligner.acquire(Frame(img, 0.0, 0))
        np.testing.assert_array_equal(sq.corners_px, find_squares(img, cfg, cam)[0].corners_px)
        assert np.linalg.norm(sq.corners_px - true_px, axis=1).max() < 0.03
