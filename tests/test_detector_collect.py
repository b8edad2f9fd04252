"""``picker detector collect``: frames the arm labels itself from each block's fiducial
square. On the simulated rig the boxes are scored against the renderer's truth; the set
it writes is one the data-set loader reads; bad input is refused before the rig opens;
a stopped run leaves a readable set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from picker.camera import load_camera
from picker.cli import main
from picker.detection.collect import Labeller, Shot, Spot, Writer, collect
from picker.detection.config import Randomisation
from picker.detection.data import load_datasets
from picker.detection.self_label import BlockShape, outline_label
from picker.fiducials import Corners, load_config
from picker.geometry import make_T, rot_x, rot_z, transform_points
from picker.paths import default_scene_path, sim_camera_path
from picker.sim.scene import load_scene


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict | None, str]:
    code = main(["detector", "collect", *args])
    out, err = capsys.readouterr()
    return code, (json.loads(out.strip().splitlines()[-1]) if code == 0 else None), err


def test_sim_labels_match_the_truth_and_load_as_a_dataset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "set"
    code, s, err = _run(capsys, "--sim", "--class", "cat", "--n", "4", "--out", str(out))
    assert code == 0, err
    assert s is not None and s["frames"] == 4 and s["labels"] >= 4
    assert s["iou_median"] >= 0.9 and s["iou_min"] >= 0.8  # the brief's bar is 0.8
    assert s["class_accuracy"] == 1.0 and s["false_labels"] == 0
    assert s["matched"] == s["labels"] and s["visible_iou90"] >= 0.9
    # blocks cut by the border in one view, known from another: iscrowd, where the truth is
    assert s["elsewhere"] >= 1 and s["elsewhere_iou_median"] >= 0.9
    assert "frame 4 (" in err  # progress on stderr
    data = load_datasets([out])  # what `detector train/eval --data DIR` read
    assert len(data) == 4 and all(im.path.suffix == ".png" for im in data.images)
    labels = [a.label for im in data.images for a in im.annotations]
    assert len(labels) == s["labels"] + s["elsewhere"] and set(labels) == {"cat"}
    crowd = [a for im in data.images for a in im.annotations if a.ignore]
    assert len(crowd) == s["ignored"] + s["elsewhere"]
    info = json.loads((out / "annotations.json").read_text())["info"]
    assert info["interrupted"] is False and "collect" in info["collected"]


def test_hil_rig_labels_match_the_truth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the real driver over the emulated bus: joint readings through the servo protocol
    out = str(tmp_path / "set")
    code, s, err = _run(capsys, "--hil", "--class", "bird", "--n", "2", "--out", out)
    assert code == 0, err
    assert s is not None and s["labels"] >= 2 and s["iou_median"] >= 0.9
    assert s["class_accuracy"] == 1.0 and s["false_labels"] == 0


def test_no_label_on_a_distractor(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # props among the blocks: paper, tape, red fiducial look-alikes, blank cubes
    out = str(tmp_path / "set")
    args = ("--sim", "--seed", "3", "--distractors", "12", "--class", "cat", "--n", "4")
    code, s, err = _run(capsys, *args, "--out", out)
    assert code == 0, err
    assert s is not None and s["labels"] >= 4 and s["false_labels"] == 0
    assert s["matched"] == s["labels"]


def test_existing_set_refused_unless_append(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "set")
    assert _run(capsys, "--sim", "--class", "fish", "--n", "1", "--out", out)[0] == 0
    code, _, err = _run(capsys, "--sim", "--class", "fish", "--n", "1", "--out", out)
    assert code == 2 and "--append" in err and "not empty" in err
    code, _, err = _run(capsys, "--sim", "--class", "fish", "--n", "1", "--out", out, "--append")
    assert code == 0, err
    assert len(load_datasets([out])) == 2  # the first frame kept, the second added


@pytest.mark.parametrize(
    ("layout", "field"),
    [
        ('[[spot]]\nxy = [0.2, 0.0]\nclass = "dog"\n', "spot[0].class"),
        ('[[spot]]\nxy = [0.2]\nclass = "cat"\n', "spot[0].xy"),
        ('[[spot]]\nxy = [0.2, nan]\nclass = "cat"\n', "spot[0].xy"),
        ('[[spot]]\nxy = [0.2, 0.0]\nclas = "cat"\n', "spot[0]"),
        ("[other]\n", "spot"),
        ("[[spot]\n", "not valid TOML"),
    ],
)
def test_bad_layout_refused_before_the_rig_opens(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], layout: str, field: str
) -> None:
    path = tmp_path / "layout.toml"
    path.write_text(layout)
    out = tmp_path / "set"
    code, _, err = _run(capsys, "--sim", "--layout", str(path), "--n", "1", "--out", str(out))
    assert code == 2 and str(path) in err and field in err
    assert not out.exists()  # nothing written, no frame taken


def test_class_not_in_the_scene_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "set"
    code, _, err = _run(capsys, "--sim", "--class", "dog", "--n", "1", "--out", str(out))
    assert code == 2 and "'dog'" in err and "cat, fish, bird, turtle" in err
    assert not out.exists()


def test_distractors_on_the_real_arm_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    intrinsics = str(sim_camera_path())
    args = ("--port", "/dev/null", "--intrinsics", intrinsics, "--distractors", "3")
    code, _, err = _run(capsys, *args, "--class", "cat", "--n", "1", "--out", str(tmp_path / "s"))
    assert code == 2 and "--distractors" in err and "--sim or --hil" in err


def test_layout_names_its_blocks_and_counts_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from picker.rigs.checks import check_rig
    from picker.rigs.open import open_rig
    from picker.rigs.spec import RigSpec

    with open_rig(check_rig(RigSpec(path=None, backend="sim"), 0)) as rig:
        xy = [b.T_world_block[:2, 3] for b in rig.world.blocks]  # type: ignore[attr-defined]
    layout = tmp_path / "layout.toml"
    layout.write_text(f'[[spot]]\nxy = [{xy[0][0] + 0.004}, {xy[0][1]}]\nclass = "bird"\n')
    out = tmp_path / "set"
    args = ("--sim", "--layout", str(layout), "--n", "3", "--out", str(out))
    code, s, err = _run(capsys, *args)
    assert code == 0, err
    assert s is not None and s["labels"] >= 1 and s["unlabelled"] >= 1
    assert s["class_accuracy"] == 1.0
    got = {a.label for im in load_datasets([out]).images for a in im.annotations}
    assert got == {"bird"}


def test_empty_table_stops_after_the_survey(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = default_scene_path().read_text()
    scene = tmp_path / "empty.toml"
    scene.write_text(text.replace("count = [3, 5]", "count = [0, 0]", 1))
    out = tmp_path / "set"
    args = ("--sim", "--scene", str(scene), "--class", "cat", "--n", "20", "--out", str(out))
    code, s, err = _run(capsys, *args)
    assert code == 0, err
    assert s is not None and s["frames"] == 3 and s["labels"] == 0  # the 3 survey views
    assert "no block seen in the survey: stopped after 3 of 20 frames" in err


def test_labeller_names_the_nearest_spot_within_a_side() -> None:
    scene = load_scene(default_scene_path())
    shape = BlockShape.from_scene(scene)
    lab = Labeller(load_camera(sim_camera_path()), shape, load_config(), Randomisation(),
                   spots=[Spot((0.2, 0.0), "cat"), Spot((0.2, 0.04), "fish")])  # fmt: skip
    assert lab.name(np.array([0.2, 0.015])) == "cat"
    assert lab.name(np.array([0.2, 0.025])) == "fish"
    assert lab.name(np.array([0.2 + 1.1 * shape.side, 0.0])) is None


def _square(T_cb: np.ndarray, reverse: bool = False) -> Corners:
    from picker.sim.world import Block

    scene = load_scene(default_scene_path())
    b = Block(0, "", scene.block_side, scene.fiducial_side, scene.fiducial_inset,
              np.eye(4), (0, 0, 0), 0)  # fmt: skip
    px = load_camera(sim_camera_path()).project(transform_points(T_cb, b.fiducials_block))
    if reverse:  # the other way round the square: IPPE's frame flips its normal
        px = px[::-1]
    return Corners(px, np.arange(4), 1.0, 60.0, 100.0)


@pytest.mark.parametrize("reverse", [False, True])
def test_outline_box_is_the_projected_cube(reverse: bool) -> None:
    camera = load_camera(sim_camera_path())
    shape = BlockShape.from_scene(load_scene(default_scene_path()))
    # top face 0.2 m ahead, turned and tilted; z of the block frame towards the camera
    T_cb = make_T(rot_x(np.pi + 0.2) @ rot_z(0.5), [0.01, -0.02, 0.2])
    lab = outline_label(_square(T_cb, reverse), camera, shape)
    assert lab is not None
    px = camera.project(transform_points(T_cb, shape.corners))
    want = (*px.min(axis=0), *px.max(axis=0))
    assert np.allclose(lab.box, want, atol=0.05)
    assert lab.visible == pytest.approx(1.0) and lab.glyph_visible == pytest.approx(1.0)


def test_block_cut_by_the_border_is_iscrowd_by_the_synthetic_rule() -> None:
    from dataclasses import replace

    from picker.detection.synth import label_ignored

    camera = load_camera(sim_camera_path())
    shape = BlockShape.from_scene(load_scene(default_scene_path()))
    # seen from straight above, right of centre: the square in the frame, the cube's
    # outline past the right border
    T_cb = make_T(rot_x(np.pi), [0.088, 0.0, 0.2])
    lab = outline_label(_square(T_cb), camera, shape)
    assert lab is not None and lab.box[2] == camera.width
    px = camera.project(transform_points(T_cb, shape.corners))
    x0, x1 = px[:, 0].min(), px[:, 0].max()
    assert lab.visible == pytest.approx((camera.width - x0) / (x1 - x0), abs=0.05)
    assert 0.5 < lab.visible < 0.95
    rule = Randomisation()
    assert label_ignored(lab.box, lab.visible, lab.glyph_visible, rule) is (
        lab.visible < rule.min_visible or lab.glyph_visible < rule.min_glyph_visible
    )
    strict = replace(rule, min_visible=0.97)
    assert label_ignored(lab.box, lab.visible, lab.glyph_visible, strict)


def test_corner_past_the_lens_fold_is_pushed_to_the_border() -> None:
    camera = load_camera(sim_camera_path())
    shape = BlockShape.from_scene(load_scene(default_scene_path()))
    # 6 cm above a block near the image corner: its outer corners project nowhere
    T_cb = make_T(rot_x(np.pi), [0.017, 0.011, 0.06])
    px = camera.project(transform_points(T_cb, shape.corners))
    assert not np.isfinite(px).all()
    lab = outline_label(_square(T_cb), camera, shape)
    assert lab is not None and lab.box[2:] == (camera.width, camera.height)
    assert lab.visible == 0.0  # cut: iscrowd


def test_stopped_run_leaves_a_readable_set(tmp_path: Path) -> None:
    scene = load_scene(default_scene_path())
    lab = Labeller(load_camera(sim_camera_path()), BlockShape.from_scene(scene), load_config(),
                   Randomisation(), label="cat")  # fmt: skip
    writer = Writer(tmp_path / "set", scene.classes, False, {"collected": "test"})

    def shots():
        for _ in range(2):
            yield Shot(np.full((480, 640, 3), 200, np.uint8), np.eye(4), "survey")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        collect(shots(), lab, writer)
    assert len(load_datasets([tmp_path / "set"])) == 2
    info = json.loads((tmp_path / "set" / "annotations.json").read_text())["info"]
    assert info["interrupted"] is True
