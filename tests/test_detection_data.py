"""COCO and Pascal VOC loaders on small folders written here; merging and class matching;
the synthetic renderer's determinism and labels; the [detector] table's validation."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.detection.coco import read_coco, write_coco
from picker.detection.config import load_randomisation
from picker.detection.data import check_classes, load_dataset, load_datasets
from picker.detection.errors import DatasetError
from picker.errors import ConfigError
from picker.paths import data_path
from picker.sim.scene import load_scene

VOC = """<annotation>
  <folder>photos</folder>
  <filename>{name}</filename>
  <size><width>64</width><height>48</height><depth>3</depth></size>
  {objects}
</annotation>
"""
OBJ = (
    "<object><name>{label}</name><difficult>{d}</difficult>"
    "<bndbox><xmin>{x0}</xmin><ymin>{y0}</ymin><xmax>{x1}</xmax><ymax>{y1}</ymax></bndbox>"
    "</object>"
)


def _image(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((48, 64, 3), 128, np.uint8))


def _voc_folder(root: Path) -> Path:
    d = root / "voc"
    _image(d / "a.jpg")
    _image(d / "b.png")
    objs = OBJ.format(label="cat", d=0, x0=11, y0=6, x1=30, y1=25)
    objs += OBJ.format(label="fish", d=1, x0=1, y0=1, x1=10, y1=10)
    (d / "a.xml").write_text(VOC.format(name="a.jpg", objects=objs))
    (d / "b.xml").write_text(
        VOC.format(name="b.png", objects=OBJ.format(label="bird", d=0, x0=20, y0=20, x1=40, y1=44))
    )
    return d


def _coco_folder(root: Path) -> Path:
    d = root / "coco"
    _image(d / "images" / "x.jpg")
    doc = {
        "images": [{"id": 7, "file_name": "x.jpg", "width": 64, "height": 48}],
        "annotations": [
            {"id": 1, "image_id": 7, "category_id": 3, "bbox": [10, 5, 20, 10], "iscrowd": 0},
            {"id": 2, "image_id": 7, "category_id": 9, "bbox": [0, 0, 4, 4], "iscrowd": 1},
        ],
        "categories": [{"id": 3, "name": "turtle"}, {"id": 9, "name": "cat"}],
    }
    (d / "annotations.json").write_text(json.dumps(doc))
    return d


def test_voc_boxes_become_pixel_edges_and_difficult_is_ignored(tmp_path: Path) -> None:
    data = load_dataset(_voc_folder(tmp_path))
    assert data.classes == ("bird", "cat", "fish")
    a = data.images[0]
    assert a.path.name == "a.jpg" and (a.width, a.height) == (64, 48)
    assert a.annotations[0].box == (10.0, 5.0, 30.0, 25.0)
    assert a.annotations[0].label == "cat" and not a.annotations[0].ignore
    assert a.annotations[1].ignore
    assert data.images[1].path.name == "b.png"


def test_coco_reads_names_not_ids_and_round_trips(tmp_path: Path) -> None:
    data = load_dataset(_coco_folder(tmp_path))
    assert data.classes == ("turtle", "cat")
    im = data.images[0]
    assert im.path == tmp_path / "coco" / "images" / "x.jpg"
    assert [(a.label, a.box, a.ignore) for a in im.annotations] == [
        ("turtle", (10.0, 5.0, 30.0, 15.0), False),
        ("cat", (0.0, 0.0, 4.0, 4.0), True),
    ]
    out = tmp_path / "coco" / "copy.json"
    write_coco(out, data)
    again = read_coco(out)
    assert again.classes == data.classes
    assert [(a.label, a.box, a.ignore) for a in again.images[0].annotations] == [
        (a.label, a.box, a.ignore) for a in im.annotations
    ]


def test_merge_matches_classes_by_name_and_refuses_unknown_classes(tmp_path: Path) -> None:
    merged = load_datasets([_voc_folder(tmp_path), _coco_folder(tmp_path)])
    assert merged.classes == ("bird", "cat", "fish", "turtle")
    assert len(merged) == 3
    check_classes(merged, ("cat", "fish", "bird", "turtle"), "x")
    write_coco(tmp_path / "merged" / "annotations.json", merged)
    again = load_dataset(tmp_path / "merged")
    assert again.classes == merged.classes
    assert [im.path.resolve() for im in again.images] == [im.path.resolve() for im in merged.images]
    assert all(im.path.exists() for im in again.images)
    with pytest.raises(DatasetError, match=r"\['turtle'\] are not in the model's classes"):
        check_classes(merged, ("cat", "fish", "bird"), tmp_path / "coco")


def test_malformed_files_are_named(tmp_path: Path) -> None:
    d = _coco_folder(tmp_path)
    doc = json.loads((d / "annotations.json").read_text())
    doc["annotations"][0]["bbox"] = [1, 2, 0, 5]
    (d / "annotations.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=r"annotations.json: annotations\[0\] \(id 1\)\.bbox"):
        load_dataset(d)
    v = _voc_folder(tmp_path)
    (v / "a.xml").write_text("<annotation><filename>a.jpg</filename></annotation>")
    with pytest.raises(DatasetError, match=r"a.xml: annotation/size: missing"):
        load_dataset(v)
    with pytest.raises(DatasetError, match="no annotations.json"):
        load_dataset(tmp_path)


def test_synthetic_samples_are_deterministic_and_labelled() -> None:
    from picker.detection.synth import SynthRenderer

    path = data_path("sim", "default.toml")
    synth = SynthRenderer(load_scene(path), load_randomisation(path))
    a, b = synth.sample(3, 5), synth.sample(3, 5)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.boxes, b.boxes)
    assert a.image.shape == (240, 320, 3)
    counts = []
    for i in range(12):
        s = synth.sample(11, i)
        counts.append(int((~s.ignore).sum()))
        assert set(s.labels) <= {"cat", "fish", "bird", "turtle"}
        assert np.all(s.boxes[:, :2] >= 0) and np.all(s.boxes[:, 2] <= 320)
        assert np.all(s.boxes[:, 3] <= 240) and np.all(s.boxes[:, 2:] > s.boxes[:, :2])
    assert sum(counts) >= 8  # labelled blocks in most images (0-6 blocks, some cut or hidden)
    assert not np.array_equal(synth.sample(3, 6).image, a.image)


def test_detector_table_errors_name_file_and_key(tmp_path: Path) -> None:
    p = tmp_path / "scene.toml"
    p.write_text("[detector]\nblock_count = [4, 2]\n")
    with pytest.raises(ConfigError, match=r"scene.toml: detector.block_count: expected \[min"):
        load_randomisation(p)
    p.write_text("[detector]\ngreyscale_p = 1.5\n")
    with pytest.raises(ConfigError, match=r"detector.greyscale_p: expected a probability"):
        load_randomisation(p)
    p.write_text("[detector]\nnoise = [1, 2]\n")
    with pytest.raises(ConfigError, match=r"unknown keys \['noise'\]"):
        load_randomisation(p)
    assert load_randomisation(data_path("sim", "default.toml")).image_size == (320, 240)


def test_a_block_whose_glyph_is_out_of_view_is_ignored_by_the_label_rule() -> None:
    from dataclasses import replace

    from picker.detection.synth import SynthRenderer

    path = data_path("sim", "default.toml")
    rand = load_randomisation(path)
    assert (rand.min_visible, rand.min_glyph_visible) == (0.6, 0.5)
    strict = SynthRenderer(load_scene(path), rand)
    lax = SynthRenderer(load_scene(path), replace(rand, min_glyph_visible=0.0))
    # seed 9001, image 192: a block with two thirds of its outline but a third of its glyph
    s, t = strict.sample(9001, 192), lax.sample(9001, 192)
    assert np.array_equal(s.image, t.image) and np.array_equal(s.boxes, t.boxes)
    k = int(np.argmin(np.where(s.visible >= 0.6, s.glyph_visible, 9.0)))
    assert s.visible[k] >= 0.6 and s.glyph_visible[k] < 0.5
    assert s.ignore[k] and not t.ignore[k]
    whole = strict.sample(9001, 3)  # blocks wholly in view: outline and glyph all seen
    assert np.all(whole.glyph_visible[whole.visible > 0.99] > 0.99)
    assert np.all((s.glyph_visible >= 0) & (s.glyph_visible <= 1))
