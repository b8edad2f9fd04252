"""The detector commands as a new user meets them: ``dataset`` finds its default scene from
any folder, ``predict --json``, and ``eval`` says which boxes it ignored and why."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.cli import main
from picker.detection.data import Annotation, ImageRecord, LabelledSet
from picker.detection.evaluate import Prediction, evaluate
from picker.paths import data_path, default_scene_path

SHIPPED = data_path("models", "blocks")
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_dataset_finds_its_default_scene_outside_the_checkout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # "sim/default.toml" is not here
    assert main(["detector", "dataset", "--n", "1", "--image-size", "64x48", "--out", "a"]) == 0
    info = json.loads((tmp_path / "a" / "annotations.json").read_text())["info"]
    assert info["scene"] == str(default_scene_path())
    # a scene named as in the checkout resolves to the shipped one, as `run --scene` does
    args = ["--scene", "sim/default.toml", "--n", "1", "--image-size", "64x48", "--out", "b"]
    assert main(["detector", "dataset", *args]) == 0


def _frame(tmp_path: Path) -> Path:
    from picker.detection.config import load_randomisation
    from picker.detection.synth import SynthRenderer
    from picker.sim.scene import load_scene

    path = default_scene_path()
    synth = SynthRenderer(load_scene(path), load_randomisation(path))
    s = next(s for i in range(20) if (~(s := synth.sample(4, i)).ignore).sum() >= 2)
    f = tmp_path / "frame.png"
    cv2.imwrite(str(f), s.image)
    return f


def test_predict_json_is_one_object_with_each_detection(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frame = _frame(tmp_path)
    args = ["detector", "predict", str(frame), "--weights", str(SHIPPED)]
    assert main([*args, "--out", str(tmp_path / "o"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (im,) = doc["images"]
    assert im["image"] == str(frame) and Path(im["drawn"]).is_file()
    dets = im["detections"]
    assert dets and all(d["score"] >= 0.5 for d in dets)
    h, w = cv2.imread(str(frame)).shape[:2]
    for d in dets:
        x0, y0, x1, y1 = d["box_px"]
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
        assert d["label"] in ("cat", "fish", "bird", "turtle")
    assert main([*args, "--out", str(tmp_path / "p")]) == 0  # the text form says the same
    text = capsys.readouterr().out
    assert text.count(",") + 1 == len(dets) and all(d["label"] in text for d in dets)


def test_eval_counts_what_it_ignored() -> None:
    """A detection on an ignored (iscrowd / difficult) box is no false positive; missing
    that box is no miss; both are reported."""
    rec = ImageRecord(
        Path("x.png"),
        320,
        240,
        [Annotation((10, 10, 60, 60), "cat"), Annotation((200, 100, 260, 160), "fish", True)],
    )
    pred = Prediction(
        np.array([[11, 10, 60, 61], [201, 101, 259, 160], [100, 150, 140, 200]], float),
        ["cat", "fish", "cat"],
        np.array([0.9, 0.8, 0.7]),
    )
    res = evaluate(LabelledSet(("cat", "fish"), [rec]), [pred], ("cat", "fish"))
    assert res["boxes"] == 1 and res["ignored_boxes"] == 1
    assert res["ignored_detections"] == 1 and res["false_positives"] == 1
    assert res["misses"] == 0


def test_eval_text_explains_ignored_boxes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "set"
    (d / "images").mkdir(parents=True)
    cv2.imwrite(str(d / "images" / "x.png"), np.full((240, 320, 3), 90, np.uint8))
    anns = [
        {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 50, 50], "iscrowd": 0},
        {"id": 2, "image_id": 1, "category_id": 1, "bbox": [100, 10, 50, 50], "iscrowd": 1},
        {"id": 3, "image_id": 1, "category_id": 1, "bbox": [200, 10, 50, 50], "iscrowd": 1},
    ]
    doc = {
        "images": [{"id": 1, "file_name": "x.png", "width": 320, "height": 240}],
        "annotations": anns,
        "categories": [{"id": 1, "name": "cat"}],
    }
    (d / "annotations.json").write_text(json.dumps(doc))
    assert main(["detector", "eval", "--weights", str(SHIPPED), "--data", str(d)]) == 0
    out = capsys.readouterr().out
    assert "images 1, boxes 1" in out
    assert "ignored boxes 2 (COCO iscrowd / VOC difficult" in out
    assert "neither as misses nor" in out and "as false positives" in out
