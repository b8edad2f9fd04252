"""Blocks from photos (issue 17, item 2): a scene's ``[blocks.faces]`` paints each class's
photo on its blocks' top faces in place of the procedural glyph, in the simulated camera
and in the detector's synthetic data; bad entries are one clear error each.

The photos and their scene are in tests/data/faces (crops of scikit-image's sample photos).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.camera import sim_camera
from picker.cli import main
from picker.errors import ConfigError
from picker.paths import data_path
from picker.poses import camera_down
from picker.sim.render import Lighting, Renderer
from picker.sim.scene import load_scene
from picker.sim.textures import TOP_TEXTURE_PX, block_top
from picker.sim.world import Block, World, make_world

FACES_DIR = Path(__file__).parent / "data" / "faces"
FACES = FACES_DIR / "scene.toml"
DEFAULT = data_path("sim", "default.toml")
PHOTOS = {
    "astronaut": "astronaut.jpg",
    "camera": "camera.jpg",
    "chelsea": "chelsea.png",
    "rocket": "rocket.jpg",
}


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(sim_camera())


def _photo_square(name: str) -> np.ndarray:
    """The class's photo, centred square, at the texture size (as the renderer should use it)."""
    img = cv2.imread(str(FACES_DIR / PHOTOS[name]))
    h, w = img.shape[:2]
    s = min(h, w)
    sq = img[(h - s) // 2 : (h - s) // 2 + s, (w - s) // 2 : (w - s) // 2 + s]
    return cv2.resize(sq, (TOP_TEXTURE_PX, TOP_TEXTURE_PX), interpolation=cv2.INTER_AREA)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    """Normalised cross-correlation of two grey images of one size."""
    a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY).astype(float)
    b = cv2.cvtColor(b, cv2.COLOR_BGR2GRAY).astype(float)
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def _top_face(image: np.ndarray, top_px: np.ndarray) -> np.ndarray:
    """The block's top face rectified into the texture's frame (texel (0, 0) at the block's
    (+x, +y) corner, as picker.sim.render maps it)."""
    n = TOP_TEXTURE_PX - 1
    tex = np.array([[0, 0], [0, n], [n, n], [n, 0]], np.float32)
    H = cv2.getPerspectiveTransform(np.asarray(top_px, np.float32), tex)
    return cv2.warpPerspective(image, H, (TOP_TEXTURE_PX, TOP_TEXTURE_PX), flags=cv2.INTER_AREA)


def _centre(face: np.ndarray) -> np.ndarray:
    """The face's middle half (clear of the fiducial squares in its corners)."""
    q = TOP_TEXTURE_PX // 4
    return face[q:-q, q:-q]


def _above(world: World, block: Block, height: float = 0.1) -> np.ndarray:
    x, y, z = block.T_world_block[:3, 3]
    return camera_down(float(x), float(y), float(z) + height)


def _copy_faces(tmp_path: Path, old: str = "", new: str = "") -> Path:
    """The faces scene and its photos copied into ``tmp_path``, with one text edit."""
    for p in FACES_DIR.iterdir():
        shutil.copy(p, tmp_path / p.name)
    scene = tmp_path / "scene.toml"
    text = scene.read_text()
    assert old in text, old
    scene.write_text(text.replace(old, new, 1))
    return scene


class TestSmoke:
    def test_the_faces_scene_gives_every_class_its_photo(self) -> None:
        s = load_scene(FACES)
        assert s.classes == ("astronaut", "camera", "chelsea", "rocket")
        assert {b.label for b in s.bins} == set(s.classes)
        for c in s.classes:
            assert s.face_of(c) == str(FACES_DIR / PHOTOS[c])
        w = make_world(s, 1)
        assert all(b.face == s.face_of(b.label) for b in w.blocks)
        assert all(b.face is None for b in make_world(load_scene(DEFAULT), 1).blocks)

    def test_dataset_command_renders_the_faces(self, tmp_path: Path) -> None:
        """``picker detector dataset`` on the faces scene: its images are those of the
        default scene with the same seed (same worlds, poses and randomisation), except
        on the blocks' faces, which differ: the photos replaced the glyphs."""
        args = ["detector", "dataset", "--n", "4", "--seed", "3", "--workers", "1"]
        assert main([*args, "--scene", str(FACES), "--out", str(tmp_path / "f")]) == 0
        assert main([*args, "--scene", str(DEFAULT), "--out", str(tmp_path / "d")]) == 0
        faces = json.loads((tmp_path / "f" / "annotations.json").read_text())
        glyphs = json.loads((tmp_path / "d" / "annotations.json").read_text())
        assert [c["name"] for c in faces["categories"]] == list(load_scene(FACES).classes)
        assert faces["info"]["faces"]["rocket"].endswith("rocket.jpg")
        boxes = [a["bbox"] for a in faces["annotations"]]
        assert boxes == [a["bbox"] for a in glyphs["annotations"]] and len(boxes) >= 4
        changed = 0
        for im in faces["images"]:
            a = cv2.imread(str(tmp_path / "f" / im["file_name"])).astype(int)
            b = cv2.imread(str(tmp_path / "d" / im["file_name"])).astype(int)
            near = np.zeros(a.shape[:2], bool)  # the blocks' boxes, and JPEG's 16 px blocks
            for ann in (x for x in faces["annotations"] if x["image_id"] == im["id"]):
                x, y, bw, bh = ann["bbox"]
                # blur spreads a face a few px; chroma upsampling reads across blocks
                x0, y0 = max(int(x - 6) // 16 * 16 - 2, 0), max(int(y - 6) // 16 * 16 - 2, 0)
                near[y0 : int(y + bh + 6) // 16 * 16 + 18, x0 : int(x + bw + 6) // 16 * 16 + 18] = 1
                inside = np.abs(a - b)[int(y) : int(y + bh), int(x) : int(x + bw)]
                changed += bool(inside.mean() > 8)
            assert np.abs(a - b)[~near].max() == 0, "only the blocks' faces differ"
        assert changed >= len(boxes) // 2  # blocks cut by the border or an occluder may not

    def test_run_places_blocks_given_only_as_photos(self, tmp_path: Path, capsys) -> None:
        report = tmp_path / "report.json"
        argv = ["run", "--sim", "--scene", str(FACES), "--detector", "truth", "--seed", "1"]
        code = main([*argv, "--count", "1", "--json", "--quiet", "--report", str(report)])
        r = json.loads(capsys.readouterr().out)
        assert code == 0 and r["placed"] == 1, r
        placed = [b for b in r["blocks"] if b["outcome"] == "placed"]
        assert {b["class"] for b in placed} <= set(PHOTOS) and len(placed) == 1


class TestCorrectness:
    @pytest.mark.parametrize("seed", [1, 2])
    def test_the_photo_is_on_the_top_face(self, renderer: Renderer, seed: int) -> None:
        """Rectified from the ideal canvas, each block's top face correlates with its own
        photo (> 0.9) and not with the other classes' (< 0.5); the fiducials are red over
        it as on any block."""
        world = make_world(load_scene(FACES), seed)
        for block in world.blocks:
            T_wc = _above(world, block)
            canvas = renderer.render_ideal(world, T_wc).copy()
            T_cb = np.linalg.inv(T_wc) @ block.T_world_block
            top = renderer.ideal_px((T_cb[:3, :3] @ block.corners_block()[:4].T).T + T_cb[:3, 3])
            face = _top_face(canvas, top)
            scores = {c: _ncc(_centre(face), _centre(_photo_square(c))) for c in PHOTOS}
            assert scores[block.label] > 0.9, scores
            assert max(v for c, v in scores.items() if c != block.label) < 0.5, scores
            k = int(TOP_TEXTURE_PX * (block.fiducial_inset + block.fiducial_side / 2) / block.side)
            for r, c in ((k, k), (k, -k - 1), (-k - 1, k), (-k - 1, -k - 1)):
                b, g, red = face[r, c].astype(int)
                assert red > 150 and g < 60 and b < 60, (block.label, face[r, c])

    def test_the_photo_survives_lens_lighting_and_noise(self, renderer: Renderer) -> None:
        """The sensor frame (distortion, a sampled lighting with blur and noise) still shows
        the photo: rectified from the projected corners it correlates best with its own."""
        scene = load_scene(FACES)
        world = make_world(scene, 3)
        rng = np.random.default_rng(0)
        for block in world.blocks:
            T_wc = _above(world, block, 0.12)
            lighting = Lighting.sample(scene.lighting, rng)
            image, truth = renderer.render(world, T_wc, lighting)
            T_cb = next(b.T_camera_block for b in truth.blocks if b.id == block.id)
            P = (T_cb[:3, :3] @ block.corners_block()[:4].T).T + T_cb[:3, 3]
            face = _top_face(image, renderer.camera.project(P))
            scores = {c: _ncc(_centre(face), _centre(_photo_square(c))) for c in PHOTOS}
            assert max(scores, key=scores.__getitem__) == block.label, scores
            assert scores[block.label] > 0.75, scores

    def test_procedural_glyphs_are_unchanged_without_faces(self, renderer: Renderer) -> None:
        """The default scene's pixels are those of before faces (and before the glyphs'
        shapes moved to sim/glyphs.toml): texture and frame hashes taken then."""
        before = {
            "cat": "12bf0ffd264d1d30333d9bdc6a0529dfe88c24b6",
            "fish": "d01f19232afe01f4a006709dd80ea291f01a8480",
            "bird": "20c53ba04c28a6600b358a65b53f65229f2cc9b1",
            "turtle": "5cbc29c5ff653896dbce435487f49ddc3422fcc9",
        }
        for label, digest in before.items():
            tex = block_top(label, 1, (40, 40, 40), 0.6)
            assert hashlib.sha1(tex.tobytes()).hexdigest() == digest, label
        scene = load_scene(DEFAULT)
        lighting = Lighting.sample(scene.lighting, np.random.default_rng(1))
        img, _ = renderer.render(make_world(scene, 1), camera_down(0.2, 0.0, 0.25), lighting)
        digest = hashlib.sha1(img.tobytes()).hexdigest()
        assert digest == "2791aae28f2c6c381df3d203b2c7e693817d2352"

    def test_a_photo_of_any_size_fills_the_texture(self, tmp_path: Path) -> None:
        rng = np.random.default_rng(0)
        big = rng.integers(0, 255, (700, 1000, 3), dtype=np.uint8)
        cv2.imwrite(str(tmp_path / "big.png"), big)
        cv2.imwrite(str(tmp_path / "grey.png"), big[:40, :40, 0])  # one channel
        rgba = np.dstack([big[:9, :9], np.full((9, 9), 255, np.uint8)])
        cv2.imwrite(str(tmp_path / "tiny.png"), rgba)  # 9 x 9 with alpha
        scene = _copy_faces(tmp_path)
        text = scene.read_text().replace('rocket = "rocket.jpg"', 'rocket = "big.png"')
        text = text.replace('camera = "camera.jpg"', 'camera = "grey.png"')
        scene.write_text(text.replace('chelsea = "chelsea.png"', 'chelsea = "tiny.png"'))
        s = load_scene(scene)
        for c in ("rocket", "camera", "chelsea"):
            tex = block_top(c, 0, (0, 0, 0), 0.6, s.face_of(c))
            assert tex.shape == (TOP_TEXTURE_PX, TOP_TEXTURE_PX, 3) and tex.dtype == np.uint8
        crop = cv2.resize(big[:, 150:850], (TOP_TEXTURE_PX,) * 2, interpolation=cv2.INTER_AREA)
        got = block_top("rocket", 0, (0, 0, 0), 0.6, s.face_of("rocket"))
        np.testing.assert_array_equal(got, crop)  # the centred square, not a squeeze

    def test_classes_default_to_the_faces_in_file_order(self, tmp_path: Path) -> None:
        scene = _copy_faces(tmp_path, 'classes = ["astronaut", "camera", "chelsea", "rocket"]\n')
        text = scene.read_text()
        i = text.index("\n[blocks.faces]") + 1
        j = text.index("[[bin]]")
        order = 'rocket = "rocket.jpg"\nastronaut = "astronaut.jpg"\n'
        order += 'camera = "camera.jpg"\nchelsea = "chelsea.png"\n\n'
        scene.write_text(text[:i] + "[blocks.faces]\n" + order + text[j:])
        assert load_scene(scene).classes == ("rocket", "astronaut", "camera", "chelsea")

    def test_a_photo_replaces_the_glyph_of_its_class(self, tmp_path: Path) -> None:
        """The default scene with one photo: that class is painted from it, the rest keep
        their glyphs."""
        shutil.copy(FACES_DIR / "camera.jpg", tmp_path / "mine.jpg")
        text = DEFAULT.read_text().replace(
            "\n[[bin]]", '\n[blocks.faces]\nfish = "mine.jpg"\n\n[[bin]]', 1
        )
        (tmp_path / "scene.toml").write_text(text)
        s = load_scene(tmp_path / "scene.toml")
        assert s.face_of("fish") == str(tmp_path / "mine.jpg") and s.face_of("cat") is None
        tex = block_top("fish", 1, (40, 40, 40), 0.6, s.face_of("fish"))
        assert _ncc(tex, cv2.resize(cv2.imread(str(tmp_path / "mine.jpg")), tex.shape[:2])) > 0.95
        assert _ncc(tex, block_top("fish", 1, (40, 40, 40), 0.6)) < 0.5


class TestEdge:
    def test_a_photo_that_is_not_square_warns_once(self, tmp_path: Path, capsys) -> None:
        scene = _copy_faces(tmp_path)
        load_scene(scene)
        load_scene(scene)
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert "warning" in err[0] and str(tmp_path / "rocket.jpg") in err[0]
        assert "96 x 128 px" in err[0] and "blocks.faces.rocket" in err[0]

    def test_square_photos_and_quiet_loads_do_not_warn(self, tmp_path: Path, capsys) -> None:
        load_scene(_copy_faces(tmp_path), warn=False)
        load_scene(DEFAULT)
        assert capsys.readouterr().err == ""

    @pytest.mark.parametrize(
        ("old", "new", "key", "fragment"),
        [
            ('rocket = "rocket.jpg"', 'dog = "rocket.jpg"', "blocks.faces.dog", "'dog'"),
            ('rocket = "rocket.jpg"', 'rocket = "nope.png"', "blocks.faces.rocket", "nope.png"),
            ('rocket = "rocket.jpg"', 'rocket = "README.md"', "blocks.faces.rocket", "README.md"),
            ('rocket = "rocket.jpg"', 'rocket = "empty.png"', "blocks.faces.rocket", "empty.png"),
            ('rocket = "rocket.jpg"', 'rocket = "."', "blocks.faces.rocket", "folder"),
            ('rocket = "rocket.jpg"', "rocket = 3", "blocks.faces.rocket", "got 3"),
            ('rocket = "rocket.jpg"', 'rocket = ""', "blocks.faces.rocket", "got ''"),
            ('rocket = "rocket.jpg"', "", "blocks.classes", "got 'rocket'"),
        ],
        ids=["unknown-class", "missing", "not-an-image", "empty", "folder", "number", "blank"]
        + ["no-photo-no-glyph"],
    )
    def test_bad_faces_are_one_clear_error(
        self, tmp_path: Path, old: str, new: str, key: str, fragment: str
    ) -> None:
        scene = _copy_faces(tmp_path, old, new)
        (tmp_path / "empty.png").write_bytes(b"")
        with pytest.raises(ConfigError) as e:
            load_scene(scene)
        msg = str(e.value)
        assert msg.startswith(f"{scene}: {key}:") and fragment in msg, msg

    def test_the_cli_reports_a_bad_face_without_traceback(self, tmp_path: Path, capsys) -> None:
        scene = _copy_faces(tmp_path, 'rocket = "rocket.jpg"', 'rocket = "nope.png"')
        code = main(["sim", "render", "--scene", str(scene), "--out", str(tmp_path / "f.png")])
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err
        assert f"error: {scene}: blocks.faces.rocket: 'nope.png': no such file" in err

    def test_a_glyph_class_beside_photo_classes_keeps_its_glyph(self, tmp_path: Path) -> None:
        four = 'classes = ["astronaut", "camera", "chelsea", "rocket"]'
        scene = _copy_faces(tmp_path, four, four.replace("rocket", "cat"))
        text = scene.read_text().replace('rocket = "rocket.jpg"\n', "")
        scene.write_text(text.replace('label = "rocket"', 'label = "cat"'))
        s = load_scene(scene)
        assert s.face_of("cat") is None and s.face_of("camera") is not None


class TestNoClassInCode:
    def test_overlay_colours_come_from_the_names(self) -> None:
        """The truth overlay colours a class from its name (the code lists none): the
        default scene's as before (docs/frame.png is unchanged), the photo classes apart."""
        from picker.viz.rerun_log import label_bgr

        old = {
            "cat": (200, 120, 30),
            "fish": (40, 160, 40),
            "bird": (30, 170, 230),
            "turtle": (160, 60, 160),
        }
        assert {c: label_bgr(c) for c in old} == old
        assert len({label_bgr(c) for c in PHOTOS}) == len(PHOTOS)

    def test_the_glyphs_are_the_shipped_data_file(self) -> None:
        from picker.sim.glyphs import glyph_names, load_glyphs

        assert glyph_names() == ("bird", "cat", "fish", "turtle")
        assert [s.kind for s in load_glyphs()["fish"]] == ["ellipse", "polygon", "polygon", "hole"]

    @pytest.mark.parametrize(
        ("text", "fragment"),
        [
            ("dog = [{ ellipse = [0.0, 0.0, 0.5] }]", "dog[0].ellipse"),
            ("dog = [{ polygon = [[0.0, 0.0], [0.5, 0.5]] }]", "dog[0].polygon"),
            ("dog = [{ ellipse = [0.0, 0.0, 0.5, 0.5], hole = [0.0, 0.0, 0.1] }]", "dog[0]"),
            ("dog = [{ circle = [0.0, 0.0, 0.5] }]", "dog[0].circle"),
            ("dog = []", "dog"),
            ("dog = [{ hole = [0.0, 9.0, 0.1] }]", "dog[0].hole"),
        ],
    )
    def test_a_bad_glyph_file_names_the_glyph(self, tmp_path: Path, text: str, fragment: str):
        from picker.sim.glyphs import load_glyphs

        p = tmp_path / "glyphs.toml"
        p.write_text(text + "\n")
        with pytest.raises(ConfigError) as e:
            load_glyphs(p)
        assert str(e.value).startswith(f"{p}: {fragment}"), str(e.value)
