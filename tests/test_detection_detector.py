"""The shipped weights: they load, detect in 640x480 frames, score mAP@0.5 >= 0.9 on a few
dozen freshly rendered images (a seed never used in training), and weights whose model
card disagrees with them are refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from picker.detection.detector import Detection, Detector
from picker.detection.errors import ModelCardError
from picker.detection.evaluate import iou_matrix
from picker.detection.make_dataset import render_dataset
from picker.paths import data_path

SHIPPED = data_path("models", "blocks")
#: Never used for training data (the card lists the training seeds).
FRESH_SEED = 20261215


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fresh")
    # at the camera's 640x480, as frames come: the class stage cuts its crops from them
    render_dataset(
        data_path("sim", "default.toml"), 36, FRESH_SEED, out, progress=False, image_size=(640, 480)
    )
    return out


def test_shipped_weights_are_small_and_match_the_scene() -> None:
    card = json.loads((SHIPPED / "model.json").read_text())
    assert (SHIPPED / "model.pt").stat().st_size <= 25 * 2**20
    assert (SHIPPED / "classifier.pt").stat().st_size <= 25 * 2**20
    assert card["classes"] == ["cat", "fish", "bird", "turtle"]
    assert card["classifier"]["config"]["classes"] == card["classes"]
    seeds = [d.get("seed") for d in card["data"] + card["classifier"]["data"]]
    assert FRESH_SEED not in seeds and 9001 not in seeds  # 9001: the card's held-out set
    assert Detector.load(SHIPPED).classifier is not None


def test_ci_evaluation_on_fresh_images(
    fresh: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from picker.cli import main

    argv = ["detector", "eval", "--weights", str(SHIPPED), "--data", str(fresh)]
    assert main([*argv, "--json", "--out", str(tmp_path / "worst")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert {"map50", "map50_95", "per_class_ap", "class_accuracy"} <= set(res)
    assert len(list((tmp_path / "worst").glob("worst_*.png"))) == 8
    assert res["boxes"] >= 30
    assert res["map50"] >= 0.9, res
    assert res["class_accuracy"] >= 0.95, res  # 0.995 on the card's 300 held-out images


def test_detect_returns_boxes_in_frame_pixels() -> None:
    from dataclasses import replace

    from picker.detection.config import load_randomisation
    from picker.detection.synth import SynthRenderer
    from picker.sim.scene import load_scene

    path = data_path("sim", "default.toml")
    rand = replace(load_randomisation(path), image_size=(640, 480), block_count=(3, 3))
    synth = SynthRenderer(load_scene(path), rand)
    det = Detector.load(SHIPPED)
    n = located = right = 0
    for i in range(6):
        s = synth.sample(FRESH_SEED, i)
        dets = det.detect(s.image)
        assert all(isinstance(d, Detection) and d.score >= 0.5 for d in dets)
        boxes = np.array([d.box_px for d in dets], float).reshape(-1, 4)
        for box, label, ignore in zip(s.boxes, s.labels, s.ignore, strict=True):
            if ignore:
                continue
            n += 1
            iou = iou_matrix(box[None, :], boxes)[0]
            if len(iou) and iou.max() >= 0.5:  # boxes in 640x480 frame pixels
                located += 1
                right += dets[int(iou.argmax())].label == label
    assert n >= 8
    assert located >= 0.8 * n, (located, n)
    assert right >= 0.5 * n, (right, n)


def _copy(tmp_path: Path) -> Path:
    dst = tmp_path / "m"
    shutil.copytree(SHIPPED, dst)
    return dst


def test_a_card_that_disagrees_with_the_weights_is_refused(tmp_path: Path) -> None:
    m = _copy(tmp_path)
    card = json.loads((m / "model.json").read_text())
    card["classes"] = ["cat", "fish", "bird", "dog"]
    (m / "model.json").write_text(json.dumps(card))
    with pytest.raises(ModelCardError, match=r"model.json: classes: card says classes"):
        Detector.load(m)
    card["classes"] = ["cat", "fish", "bird", "turtle"]
    card["input_size"] = [640, 480]
    (m / "model.json").write_text(json.dumps(card))
    with pytest.raises(ModelCardError, match=r"input_size: card says input size \[640, 480\]"):
        Detector.load(m)
    (m / "model.json").unlink()
    with pytest.raises(ModelCardError, match="no model card"):
        Detector.load(m)
