"""Red fiducials: extraction, grouping, ordering and tracking against the renderer's truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.bench.fiducials import eligible_fiducials, match_errors
from picker.camera import sim_camera
from picker.cli import main
from picker.errors import ConfigError
from picker.fiducials import (
    Blob,
    CornerTracker,
    FiducialConfig,
    extract,
    extract_blobs,
    group_squares,
    load_config,
    order_corners,
)
from picker.paths import data_path, default_scene_path
from picker.poses import camera_down
from picker.rigs.sim import make_rig
from picker.sim.render import Lighting, Renderer
from picker.sim.scene import load_scene
from picker.sim.world import World, block_pose, make_world

GREY_BGR = (200, 205, 210)


@pytest.fixture(scope="module")
def cfg() -> FiducialConfig:
    return load_config()


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(sim_camera())


@pytest.fixture(scope="module")
def scene():
    return load_scene(default_scene_path())


def one_block_world(scene, x: float = 0.2, y: float = 0.0, yaw: float = 0.0) -> World:
    world = make_world(scene, 0)
    world.blocks = world.blocks[:1]
    world.blocks[0].T_world_block = block_pose(x, y, yaw, scene.block_side)
    return world


def hsv_bgr(h: int, s: int, v: int) -> tuple[int, int, int]:
    px = cv2.cvtColor(np.uint8([[[h, s, v]]]), cv2.COLOR_HSV2BGR)[0, 0]
    return tuple(int(c) for c in px)


def squares_image(squares: list[tuple[tuple[int, int, int, int], tuple[int, int, int]]]):
    """Grey 640x480 image with filled rectangles ((x0, y0, x1, y1) inclusive, BGR)."""
    img = np.full((480, 640, 3), GREY_BGR, np.uint8)
    for (x0, y0, x1, y1), color in squares:
        cv2.rectangle(img, (x0, y0), (x1, y1), color, -1)
    return img


def centroids(blobs: list[Blob]) -> np.ndarray:
    return np.array([b.centroid_px for b in blobs]).reshape(-1, 2)


def cover(img: np.ndarray, center_px: np.ndarray, half_px: float) -> np.ndarray:
    """A grey patch over a fiducial (copy of the image)."""
    out = img.copy()
    c = np.round(center_px).astype(int)
    h = int(math.ceil(half_px))
    cv2.rectangle(out, tuple(c - h), tuple(c + h), GREY_BGR, -1)
    return out


# ---------------------------------------------------------------------------------------
# Smoke
# ---------------------------------------------------------------------------------------


class TestSmoke:
    def test_shipped_config_loads(self, cfg: FiducialConfig) -> None:
        assert cfg.hue_low_max < cfg.hue_high_min
        assert cfg.area_px[0] < cfg.area_px[1]
        assert cfg.centroid == "weighted"

    def test_survey_frame_gives_blobs_and_blocks(self, cfg: FiducialConfig) -> None:
        rig = make_rig(None, 1)
        frame, truth = rig.camera.read_with_truth()
        blobs = extract_blobs(frame.image, cfg)
        full = [b for b in truth.blocks if b.fiducials_visible.all()]
        assert len(blobs) >= 4 * len(full) >= 4
        b = blobs[0]
        assert b.centroid_px.shape == (2,) and b.area_px > 100
        assert 0.8 < b.axis_ratio <= 1.0 and 0.9 < b.solidity <= 1.0
        x0, y0, x1, y1 = b.bbox
        assert x0 <= b.centroid_px[0] < x1 and y0 <= b.centroid_px[1] < y1
        best = extract(frame.image, cfg)
        assert best is not None and best.corners_px.shape == (4, 2) and 0 < best.score <= 1

    def test_empty_image_has_no_blobs(self, cfg: FiducialConfig) -> None:
        img = np.full((480, 640, 3), GREY_BGR, np.uint8)
        assert extract_blobs(img, cfg) == []
        assert group_squares([], cfg) == []
        assert extract(img, cfg) is None

    def test_bench_cli_prints_json(self, capsys: pytest.CaptureFixture[str]) -> None:
        assert main(["bench", "fiducials", "--frames", "4", "--seed", "2"]) == 0
        out = json.loads(capsys.readouterr().out)
        keys = {"frames", "extract_ms_median", "extract_ms_p95", "centroid_rms_px"}
        assert keys | {"detected_fraction"} <= set(out)
        assert out["frames"] == 4
        assert 0 < out["extract_ms_median"] <= out["extract_ms_p95"]
        assert out["centroid_rms_px"] < 0.3 and out["detected_fraction"] > 0.95


# ---------------------------------------------------------------------------------------
# Correctness against the renderer's ground truth
# ---------------------------------------------------------------------------------------


def views_over_heights(seed: int, heights: tuple[float, ...]):
    """Frames from a camera above each height (m above the top face), with scene lighting."""
    rig = make_rig(None, seed)
    rng = np.random.default_rng(seed)
    renderer = rig.camera.renderer
    for h in heights:
        b = rig.world.blocks[int(rng.integers(len(rig.world.blocks)))]
        x, y, z = b.T_world_block[:3, 3]
        off = rng.uniform(-0.15, 0.15, 2) * h
        T = camera_down(x + off[0], y + off[1], z + h, float(rng.uniform(-math.pi, math.pi)))
        img, truth = renderer.render(rig.world, T, Lighting.sample(rig.scene.lighting, rng))
        yield rig, img, truth


@pytest.fixture(scope="module")
def centroid_errors(cfg: FiducialConfig) -> dict[str, np.ndarray]:
    """Errors of both centroid methods over 4 seeds x (survey pose + 4 camera heights)."""
    out: dict[str, list[np.ndarray]] = {"weighted": [], "binary": []}
    n_true = 0
    for seed in range(4):
        rig = make_rig(None, seed)
        frame, truth = rig.camera.read_with_truth()  # the survey pose
        frames = [(frame.image, truth)]
        frames += [(img, t) for _, img, t in views_over_heights(seed, (0.2, 0.15, 0.11, 0.08))]
        for img, truth in frames:
            true_px = eligible_fiducials(truth, rig.world, rig.camera.model)
            n_true += len(true_px)
            for method in out:
                blobs = extract_blobs(img, cfg.replace(centroid=method))
                out[method].append(match_errors(blobs, true_px))
    errs = {k: np.vstack(v) for k, v in out.items()}
    errs["n_true"] = np.array(n_true)
    return errs


class TestCentroidAccuracy:
    def test_rms_within_0p3_px(self, centroid_errors: dict[str, np.ndarray]) -> None:
        errors = centroid_errors
        e = errors["weighted"]
        assert len(e) >= 0.99 * int(errors["n_true"]) and len(e) > 150
        rms = math.sqrt(float((e**2).sum(axis=1).mean()))
        assert rms <= 0.3, f"centroid RMS {rms:.3f} px"
        assert np.abs(e.mean(axis=0)).max() < 0.05  # no systematic shift

    def test_weighted_beats_binary(self, centroid_errors: dict[str, np.ndarray]) -> None:
        errors = centroid_errors
        """The reason the config defaults to the redness-weighted centroid."""
        rms = {
            k: math.sqrt(float((errors[k] ** 2).sum(axis=1).mean())) for k in ("weighted", "binary")
        }
        assert rms["binary"] <= 0.3
        assert rms["weighted"] < 0.9 * rms["binary"], rms

    def test_roi_restricts_search_and_keeps_centroids(self, cfg: FiducialConfig) -> None:
        rig = make_rig(None, 3)
        frame, truth = rig.camera.read_with_truth()
        full = extract_blobs(frame.image, cfg)
        block = next(b for b in truth.blocks if b.fiducials_visible.all())
        x0, y0, x1, y1 = block.box_px
        roi = (x0 - 5, y0 - 5, x1 + 5, y1 + 5)
        inside = extract_blobs(frame.image, cfg, roi)
        assert len(inside) == 4
        c = centroids(inside)
        assert (c[:, 0] >= roi[0]).all() and (c[:, 0] <= roi[2]).all()
        ref = centroids(full)
        d = np.linalg.norm(c[:, None] - ref[None], axis=-1).min(axis=1)
        np.testing.assert_allclose(d, 0, atol=1e-9)  # same blobs, same centroids
        order = order_corners(block.fiducials_px)
        np.testing.assert_allclose(order_corners(c), order, atol=0.3)


class TestGrouping:
    def test_each_block_in_view_found_once_without_roi(self, cfg: FiducialConfig) -> None:
        checked = 0
        for seed in range(4):
            rig = make_rig(None, seed)
            frame, truth = rig.camera.read_with_truth()
            cands = group_squares(extract_blobs(frame.image, cfg), cfg)
            eligible = eligible_fiducials(truth, rig.world, rig.camera.model)
            for b in truth.blocks:
                if not all(
                    np.linalg.norm(eligible - p, axis=1).min() < 1e-9 for p in b.fiducials_px
                ):
                    continue
                want = order_corners(b.fiducials_px)
                hits = [c for c in cands if np.abs(c.corners_px - want).max() < 0.5]
                assert len(hits) == 1, f"seed {seed} block {b.id}"
                checked += 1
            used = np.concatenate([c.blob_indices for c in cands])
            assert len(set(used.tolist())) == len(used)  # disjoint candidates
            assert [c.score for c in cands] == sorted((c.score for c in cands), reverse=True)
        assert checked >= 8

    def test_roi_picks_the_block_in_it(self, cfg: FiducialConfig) -> None:
        """A detection box with a wide margin takes in neighbours too; the right block wins."""
        crowded = 0
        for seed in range(3):
            rig = make_rig(None, seed)
            frame, truth = rig.camera.read_with_truth()
            blobs = extract_blobs(frame.image, cfg)
            for b in truth.blocks:
                if not b.fiducials_visible.all():
                    continue
                x0, y0, x1, y1 = b.box_px
                m = 1.2 * (x1 - x0)
                roi = (x0 - m, y0 - m, x1 + m, y1 + m)
                cands = group_squares(blobs, cfg, roi)
                want = order_corners(b.fiducials_px)
                np.testing.assert_allclose(cands[0].corners_px, want, atol=0.3)
                crowded += len(cands) > 1
        assert crowded >= 3  # the choice was really made among several blocks

    def test_rejects_mixed_and_wrongly_sized_squares(self, cfg: FiducialConfig) -> None:
        """Four blobs in a square whose spacing does not match their size are not a block."""
        tiny = [
            ((100 + dx, 100 + dy, 106 + dx, 106 + dy), (25, 20, 200))
            for dx in (0, 120)
            for dy in (0, 120)
        ]
        unequal = [
            ((300, 100, 317, 117), (25, 20, 200)),
            ((370, 100, 387, 117), (25, 20, 200)),
            ((300, 170, 317, 187), (25, 20, 200)),
            ((363, 163, 392, 192), (25, 20, 200)),  # 2.8x the others' area
        ]
        good = [
            ((100 + dx, 300 + dy, 117 + dx, 317 + dy), (25, 20, 200))
            for dx in (0, 65)
            for dy in (0, 65)
        ]
        img = squares_image(tiny + unequal + good)
        blobs = extract_blobs(img, cfg)
        assert len(blobs) == 12
        cands = group_squares(blobs, cfg)
        assert len(cands) == 1
        np.testing.assert_allclose(
            cands[0].corners_px,
            [[108.5, 308.5], [108.5, 373.5], [173.5, 373.5], [173.5, 308.5]],
            atol=0.05,
        )


class TestOrder:
    def test_upright_square_is_ccw_from_top_left(self) -> None:
        pts = np.array([[10.0, 0.0], [0.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
        np.testing.assert_array_equal(order_corners(pts), [[0, 0], [0, 10], [10, 10], [10, 0]])

    def test_independent_of_input_order_and_ccw(self) -> None:
        rng = np.random.default_rng(0)
        for ang in np.radians([-44, -30, -10, 0, 12, 30, 44]):
            c, s = math.cos(ang), math.sin(ang)
            sq = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]]) @ np.array([[c, s], [-s, c]])
            pts = sq * 40 + [320, 240]
            ref = order_corners(pts)
            for _ in range(5):
                np.testing.assert_array_equal(order_corners(pts[rng.permutation(4)]), ref)
            d = ref - ref.mean(axis=0)
            assert d[0, 0] < 0 and d[0, 1] < 0  # starts top-left (x left, y up on screen)
            # counter-clockwise on screen (y down): negative signed area in image coordinates
            area = 0.5 * np.sum(d[:, 0] * np.roll(d[:, 1], -1) - np.roll(d[:, 0], -1) * d[:, 1])
            assert area < 0

    def test_rejects_wrong_shape(self) -> None:
        with pytest.raises(ValueError, match="4 x 2"):
            order_corners(np.zeros((3, 2)))


class TestTracking:
    @pytest.mark.parametrize("height", [0.22, 0.09])
    def test_identities_survive_rotation_past_45_degrees(
        self, cfg: FiducialConfig, renderer: Renderer, scene, height: float
    ) -> None:
        world = one_block_world(scene)
        T = camera_down(0.2, 0.0, scene.block_side + height)
        rng = np.random.default_rng(1)
        tracker = None
        perm = None
        for deg in np.arange(0.0, 121.0, 3.0):
            world.blocks[0].T_world_block = block_pose(
                0.2, 0.0, math.radians(deg), scene.block_side
            )
            img, truth = renderer.render(world, T, Lighting.sample(scene.lighting, rng))
            true_px = truth.blocks[0].fiducials_px
            blobs = extract_blobs(img, cfg)
            if tracker is None:
                start = group_squares(blobs, cfg)[0]
                tracker = CornerTracker(cfg, start.corners_px, start.area_px)
                # which truth fiducial each track identity is
                perm = np.linalg.norm(start.corners_px[:, None] - true_px[None], axis=-1).argmin(1)
                assert sorted(perm.tolist()) == [0, 1, 2, 3]
                continue
            r = tracker.update(blobs)
            assert r.ok and r.lost == [] and r.extra == 0, f"{deg} deg"
            np.testing.assert_allclose(r.corners_px, true_px[perm], atol=0.3, err_msg=f"{deg} deg")
        # Re-ordering by geometry would now start elsewhere: the tracker, not the order, kept it.
        final_first = np.linalg.norm(true_px - order_corners(true_px)[0], axis=1).argmin()
        assert final_first != perm[0]

    @pytest.fixture()
    def tracked(self, cfg: FiducialConfig, renderer: Renderer, scene):
        """A block at survey distance, the tracker started on one frame."""
        world = one_block_world(scene, yaw=0.3)
        T = camera_down(0.2, 0.0, 0.25)
        rng = np.random.default_rng(4)
        img, truth = renderer.render(world, T, Lighting.sample(scene.lighting, rng))
        start = group_squares(extract_blobs(img, cfg), cfg)[0]
        tracker = CornerTracker(cfg, start.corners_px, start.area_px)
        img2, truth2 = renderer.render(world, T, Lighting.sample(scene.lighting, rng))
        return tracker, start, img2, truth2

    def test_covered_fiducial_reported_lost_then_reacquired(self, cfg, tracked) -> None:
        tracker, start, img, truth = tracked
        k = 2
        half = 0.8 * math.sqrt(start.area_px)
        covered = cover(img, start.corners_px[k], half)
        r = tracker.update(extract_blobs(covered, cfg))
        assert r.lost == [k] and not r.ok and r.extra == 0
        assert np.isnan(r.corners_px[k]).all()
        others = [j for j in range(4) if j != k]
        np.testing.assert_allclose(r.corners_px[others], start.corners_px[others], atol=0.3)
        # the lost corner is still predicted where it was, so it comes back when uncovered
        np.testing.assert_allclose(tracker.predicted_px[k], start.corners_px[k], atol=0.3)
        r = tracker.update(extract_blobs(img, cfg))
        assert r.ok and r.lost == []
        np.testing.assert_allclose(r.corners_px, start.corners_px, atol=0.3)

    def test_fiducial_hidden_by_nearer_block_is_lost(self, cfg, renderer: Renderer, scene) -> None:
        world = make_world(scene, 0)
        world.blocks = world.blocks[:2]
        far, near = world.blocks
        far.T_world_block = block_pose(0.2, 0.0, 0.0, scene.block_side)
        near.T_world_block = block_pose(0.35, 0.1, 0.0, scene.block_side)  # out of view
        T = camera_down(0.2, 0.0, 0.25)
        img, truth = renderer.render(world, T, Lighting())
        start = group_squares(extract_blobs(img, cfg), cfg)[0]
        tracker = CornerTracker(cfg, start.corners_px)
        # held 6 cm above the far block's fiducial 0, the near block hides it
        c = far.fiducial_offset
        near.T_world_block = block_pose(0.2 + c, c, 0.0, 0.09)
        img, truth = renderer.render(world, T, Lighting())
        assert not truth.blocks[0].fiducials_visible[0]
        k = int(np.linalg.norm(start.corners_px - truth.blocks[0].fiducials_px[0], axis=1).argmin())
        r = tracker.update(extract_blobs(img, cfg))
        assert r.lost == [k] and not r.ok

    def test_extra_red_blob_reported_not_used(self, cfg, tracked) -> None:
        tracker, start, img, truth = tracked
        centre = start.corners_px.mean(axis=0)
        s = int(round(math.sqrt(start.area_px) / 2))
        x, y = np.round(centre).astype(int)
        img = img.copy()
        cv2.rectangle(img, (x - s, y - s), (x + s, y + s), (25, 20, 200), -1)  # tape-red square
        blobs = extract_blobs(img, cfg)
        assert len(blobs) == 5  # the distractor passes as a fiducial on its own
        r = tracker.update(blobs)
        assert r.ok and r.lost == [] and r.extra == 1
        np.testing.assert_allclose(r.corners_px, start.corners_px, atol=0.3)

    def test_distractor_next_to_covered_corner_is_not_taken(self, cfg, tracked) -> None:
        """A covered corner stays lost even with a (smaller) red blob inside its gate."""
        tracker, start, img, truth = tracked
        k = 1
        side = math.sqrt(start.area_px)
        img = cover(img, start.corners_px[k], 0.8 * side)
        x, y = np.round(start.corners_px[k] + [0.0, 1.2 * side]).astype(int)
        h = int(side / 4)  # a quarter of the area: fails the area gate
        cv2.rectangle(img, (x - h, y - h), (x + h, y + h), (25, 20, 200), -1)
        blobs = extract_blobs(img, cfg)
        assert len(blobs) == 4
        assert (
            np.linalg.norm(centroids(blobs) - start.corners_px[k], axis=1).min() < cfg.max_jump_px
        )
        r = tracker.update(blobs)
        assert r.lost == [k] and not r.ok and r.extra == 1

    def test_update_before_reset_raises(self, cfg: FiducialConfig) -> None:
        with pytest.raises(RuntimeError, match="reset"):
            CornerTracker(cfg).update([])


# ---------------------------------------------------------------------------------------
# Edge cases
# ---------------------------------------------------------------------------------------


class TestThreshold:
    def test_both_red_hue_bands_detected(self, cfg: FiducialConfig) -> None:
        hi_red, lo_red = hsv_bgr(178, 220, 200), hsv_bgr(2, 220, 200)
        orange = hsv_bgr(14, 220, 200)
        pale = hsv_bgr(179, 60, 220)  # pink: red hue, too little saturation
        img = squares_image(
            [
                ((100, 100, 119, 119), hi_red),
                ((300, 100, 319, 119), lo_red),
                ((100, 300, 119, 319), orange),
                ((300, 300, 319, 319), pale),
            ]
        )
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        assert hsv[110, 110, 0] >= 176 and hsv[110, 310, 0] <= 3  # really the two bands
        c = centroids(extract_blobs(img, cfg))
        np.testing.assert_allclose(
            c[np.argsort(c[:, 0])], [[109.5, 109.5], [309.5, 109.5]], atol=1e-6
        )
        # each band is what catches its square
        only_high = extract_blobs(img, cfg.replace(hue_low_max=0))
        only_low = extract_blobs(img, cfg.replace(hue_high_min=179))
        np.testing.assert_allclose(centroids(only_high), [[109.5, 109.5]], atol=1e-6)
        np.testing.assert_allclose(centroids(only_low), [[309.5, 109.5]], atol=1e-6)

    def test_shape_filters(self, cfg: FiducialConfig) -> None:
        red = (25, 20, 200)
        img = squares_image(
            [
                ((50, 50, 69, 69), red),  # kept
                ((150, 50, 159, 119), red),  # 10 x 70 bar: axis ratio 0.14
                ((250, 50, 253, 53), red),  # 4 x 4: area below the range
                ((400, 200, 639, 479), red),  # huge, and touches the border
                ((0, 300, 19, 319), red),  # cut by the image's left border
            ]
        )
        # a hollow square: round moments (axis ratio 1) but its hull is 30 % empty
        cv2.rectangle(img, (50, 200), (79, 229), red, 7)
        blobs = extract_blobs(img, cfg)
        np.testing.assert_allclose(centroids(blobs), [[59.5, 59.5]], atol=1e-6)
        b = blobs[0]
        assert b.area_px == 400 and b.bbox == (50, 50, 70, 70)
        assert b.axis_ratio == pytest.approx(1.0) and b.solidity == pytest.approx(1.0)
        # the hollow square fails solidity only
        loose = extract_blobs(img, cfg.replace(solidity_min=0.5))
        assert len(loose) == 2
        hollow = max(loose, key=lambda b: b.area_px)
        assert hollow.axis_ratio > 0.99 and 0.6 < hollow.solidity < cfg.solidity_min

    def test_blob_cut_by_roi_is_dropped(self, cfg: FiducialConfig) -> None:
        img = squares_image([((100, 100, 119, 119), (25, 20, 200))])
        assert len(extract_blobs(img, cfg, roi=(80, 80, 140, 140))) == 1
        assert extract_blobs(img, cfg, roi=(110, 80, 140, 140)) == []

    def test_speckle_removed_pinholes_filled(self, cfg: FiducialConfig) -> None:
        img = squares_image([((100, 100, 119, 119), (25, 20, 200))])
        img[110, 110] = GREY_BGR  # pinhole: closing fills it
        img[300:302, 300:302] = (25, 20, 200)  # 2x2 speckle: opening removes it
        blobs = extract_blobs(img, cfg.replace(area_px=(1.0, 8000.0)))
        assert len(blobs) == 1 and blobs[0].area_px == 400


class TestConfigErrors:
    SHIPPED = data_path("calibration", "fiducials.toml")

    def write(self, tmp_path: Path, old: str, new: str) -> Path:
        text = self.SHIPPED.read_text()
        assert old in text
        p = tmp_path / "fid.toml"
        p.write_text(text.replace(old, new, 1))
        return p

    @pytest.mark.parametrize(
        "old, new, key, problem",
        [
            ("sat_min = 120", "", "threshold.sat_min", "missing"),
            ("sat_min = 120", 'sat_min = "high"', "threshold.sat_min", "integer"),
            ("hue_low_max = 8", "hue_low_max = 200", "threshold.hue_low_max", "[0, 179]"),
            ("hue_low_max = 8", "hue_low_max = 175", "threshold.hue_high_min", "overlap"),
            ("area_px = [40, 8000]", "area_px = [800, 40]", "blob.area_px", "min <= max"),
            ('centroid = "weighted"', 'centroid = "mean"', "blob.centroid", "weighted"),
            ("open_px = 3", "open_px = 3\nopen_size = 5", "morphology.open_size", "unknown key"),
            ("max_jump_px = 25", "max_jump_px = true", "track.max_jump_px", "number"),
        ],
    )
    def test_error_names_file_and_key(
        self, tmp_path: Path, old: str, new: str, key: str, problem: str
    ) -> None:
        p = self.write(tmp_path, old, new)
        with pytest.raises(ConfigError) as e:
            load_config(p)
        assert e.value.key == key and e.value.path == str(p)
        assert str(p) in str(e.value) and key in str(e.value) and problem in str(e.value)

    def test_not_toml_and_missing_file(self, tmp_path: Path) -> None:
        p = tmp_path / "bad.toml"
        p.write_text("[threshold\nhue_low_max = 8\n")
        with pytest.raises(ConfigError, match="not valid TOML") as e:
            load_config(p)
        assert e.value.path == str(p)
        with pytest.raises(ConfigError, match="file not found"):
            load_config(tmp_path / "nope.toml")
