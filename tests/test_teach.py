"""``picker detector teach`` (issue 17, item 4): a detector fine-tuned from the shipped
weights for a scene of photo-faced blocks, with its class layers resized to the scene's
classes, collected frames mixed in and held out, the card naming the command and figures,
``--resume`` continuing from the checkpoint step, and bad input refused in one line.

Tiny settings (a few images, a few steps): the figures are not meant to be good, only real.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from picker.cli import main
from picker.detection.card import load_weights
from picker.detection.coco import write_coco
from picker.detection.data import LabelledSet, load_dataset
from picker.detection.make_dataset import render_dataset
from picker.detection.resize import resize_classifier_state, resize_detector_state
from picker.detection.train_classifier import load_classifier

FACES = Path(__file__).parent / "data" / "faces" / "scene.toml"
CLASSES = ["astronaut", "camera", "chelsea", "rocket"]
TINY = ["--images", "3", "--heldout", "2", "--detector-steps", "2", "--batch-size", "2"]
TINY += ["--classifier-steps", "3", "--classifier-batch", "16", "--class-views", "1"]


def _teach(out: Path, work: Path, *extra: str) -> int:
    torch.set_num_threads(1)
    args = ["detector", "teach", "--scene", str(FACES), "--out", str(out), "--work", str(work)]
    return main([*args, *TINY, *extra])


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(model, work folder, collected set): one straight teach with collected frames."""
    root = tmp_path_factory.mktemp("teach")
    collected = root / "collected"  # stands in for `detector collect`'s COCO folder
    render_dataset(FACES, 2, 77, collected, progress=False, command="c", image_size=(640, 480))
    two = load_dataset(collected)  # five frames of two images: the 5th is held out
    frames = LabelledSet(two.classes, [two.images[i % 2] for i in range(5)])
    write_coco(collected / "annotations.json", frames, {"collected": "test"})
    assert _teach(root / "m", root / "work", "--collected", str(collected)) == 0
    return root / "m", root / "work", collected


def test_class_layers_have_the_scenes_classes(taught: tuple[Path, Path, Path]) -> None:
    out, _, _ = taught
    cfg, state = load_weights(out)
    assert list(cfg.classes) == CLASSES and list(cfg.input_size) == [320, 240]
    assert state["roi_heads.box_predictor.cls_score.weight"].shape[0] == 5  # + background
    assert state["roi_heads.box_predictor.bbox_pred.weight"].shape[0] == 20
    cls = load_classifier(out / "classifier.pt")
    assert list(cls.cfg.classes) == CLASSES and cls.fc.weight.shape[0] == 4
    # the box finder started from the shipped one (fine-tuned 2 steps, not re-initialised)
    _, shipped = load_weights("models/blocks")
    key = "backbone.body.0.0.weight"
    assert (state[key] - shipped[key]).abs().max() < 0.01
    assert not torch.equal(state[key], shipped[key])


def test_card_lists_the_command_and_figures(
    taught: tuple[Path, Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out, work, collected = taught
    card = json.loads((out / "model.json").read_text())
    assert card["command"].startswith("picker detector teach --scene")
    assert f"--collected {collected}" in card["command"]
    assert card["classes"] == CLASSES and card["teach"]["from"].endswith("models/blocks")
    ev = card["evaluation"]
    assert ev["images"] == 2 and 0.0 <= ev["map50"] <= 1.0
    split = card["teach"]["stages"]["collected"]
    assert (split["train"], split["heldout"], split["sets"]) == (4, 1, [str(collected)])
    (extra,) = card["evaluations"]
    assert extra["images"] == 1 and "held-out collected" in extra["note"]
    assert card["teach"]["stages"]["detector"]["steps"] == 2
    assert len(card["data"]) == 2  # the render and the collected frames not held out
    readme = (out / "README.md").read_text()
    assert f"Made by one command: `{card['command']}`" in readme
    assert "(stages: render, heldout, collected, detector 2 steps, classifier 3 steps;" in readme
    assert (
        f"- mAP@0.5: {ev['map50']}" in readme and "fine-tuned by `picker detector teach`" in readme
    )
    assert (work / "train" / "annotations.json").is_file()  # renders kept out of the model


def test_run_accepts_the_taught_detector(taught: tuple[Path, Path, Path]) -> None:
    """`picker run --scene FACES --detector OUT` passes the class check the shipped model fails."""
    from picker.errors import PickerError
    from picker.sim.scene import load_scene
    from picker.task import launch
    from picker.task.config import Table

    table = Table.from_scene(load_scene(FACES, warn=False))
    request = launch.make_request(table, None, None, None)
    det = launch.load_detector(str(taught[0]))
    launch.check_detector_classes(det, request, "taught")
    assert det.classes == tuple(CLASSES)
    with pytest.raises(PickerError, match="does not know astronaut"):
        launch.check_detector_classes(launch.load_detector("blocks"), request, "blocks")


def test_resume_continues_from_the_checkpoint_step(
    taught: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    straight, work, collected = taught
    out = tmp_path / "m"
    assert _teach(out, work, "--collected", str(collected), "--max-steps", "1") == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["stopped"] == "detector"
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 1 and not (out / "classifier.pt").exists()
    assert _teach(out, work, "--collected", str(collected), "--resume") == 0
    card = json.loads((out / "model.json").read_text())
    assert card["training"]["steps"] == 2 and len(card["training"]["resumed_with"]) == 1
    assert len(card["history"]) == 2 and "--resume" in card["history"][1]
    assert card["teach"]["stages"]["render"]["reused"] is True
    for name in ("model.pt", "classifier.pt"):  # the same weights as the straight run
        a = torch.load(straight / name, weights_only=True)["state_dict"]
        b = torch.load(out / name, weights_only=True)["state_dict"]
        assert all(torch.equal(a[k], b[k]) for k in a), name


def test_resized_rows_keep_same_name_classes() -> None:
    """A class kept by name keeps its rows; a new one starts at the mean of the old ones."""
    torch.manual_seed(0)
    state = {
        "roi_heads.box_predictor.cls_score.weight": torch.randn(3, 8),
        "roi_heads.box_predictor.cls_score.bias": torch.randn(3),
        "roi_heads.box_predictor.bbox_pred.weight": torch.randn(12, 8),
        "roi_heads.box_predictor.bbox_pred.bias": torch.randn(12),
    }
    new = resize_detector_state(state, ["cat", "fish"], ["fish", "dog", "owl"])
    w = new["roi_heads.box_predictor.cls_score.weight"]
    old = state["roi_heads.box_predictor.cls_score.weight"]
    assert w.shape == (4, 8)
    assert torch.equal(w[0], old[0]) and torch.equal(w[1], old[2])  # background, fish
    assert torch.allclose(w[2], old[1:].mean(0))
    b = new["roi_heads.box_predictor.bbox_pred.weight"].reshape(4, 4, 8)
    assert torch.equal(b[1], state["roi_heads.box_predictor.bbox_pred.weight"][8:12])
    fc = {"fc.weight": torch.randn(2, 5), "fc.bias": torch.randn(2)}
    r = resize_classifier_state(fc, ["cat", "fish"], ["fish", "dog"])
    assert torch.equal(r["fc.weight"][0], fc["fc.weight"][1]) and not r["fc.weight"][1].any()


def _error(capsys: pytest.CaptureFixture[str], rc: int) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "Traceback" not in "\n".join(err), err
    return err[-1]


def test_bad_from_and_scene_without_classes_are_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--out", str(tmp_path / "m"), "--work", str(tmp_path / "w")]
    line = _error(
        capsys, main(["detector", "teach", "--scene", str(FACES), "--from", "nope/x", *args])
    )
    assert "nope/x: --from: no such model folder" in line
    (tmp_path / "empty").mkdir()
    cmd = ["detector", "teach", "--scene", str(FACES), "--from", str(tmp_path / "empty"), *args]
    assert "no model card beside the weights" in _error(capsys, main(cmd))
    scene = tmp_path / "none.toml"
    scene.write_text(FACES.read_text().replace('classes = ["astronaut', "classes = [] #"))
    line = _error(capsys, main(["detector", "teach", "--scene", str(scene), *args]))
    assert "blocks.classes" in line and str(scene) in line
    assert not (tmp_path / "w").exists() and not (tmp_path / "m").exists()


def test_a_trained_out_or_a_foreign_collected_class_is_refused(
    taught: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, work, _ = taught
    line = _error(capsys, _teach(out, work))
    assert "holds a trained model (model.pt)" in line and "--resume" in line
    shipped = tmp_path / "shipped_set"  # the shipped glyphs: cat, fish, ...
    render_dataset("sim/default.toml", 1, 2, shipped, progress=False, command="c")
    line = _error(capsys, _teach(tmp_path / "m", work, "--collected", str(shipped)))
    assert "are not in the model's classes" in line and "astronaut" in line


def test_out_equal_to_from_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "src"  # a copy: were the check broken, the test would not touch models/
    shutil.copytree("models/blocks", src)
    before = (src / "model.pt").read_bytes()
    line = _error(capsys, _teach(src, tmp_path / "w", "--from", str(src), "--overwrite"))
    assert "is --from; teach writes a new model folder" in line
    assert (src / "model.pt").read_bytes() == before


def test_a_changed_photo_is_a_new_render(tmp_path: Path) -> None:
    """Renders in --work are reused only while the scene and its photos are unchanged."""
    from picker.detection.teach import render_key

    faces = tmp_path / "faces"
    shutil.copytree(FACES.parent, faces)
    key = render_key(faces / "scene.toml", 3, 0, (640, 480))
    assert render_key(faces / "scene.toml", 3, 0, (640, 480)) == key
    assert render_key(faces / "scene.toml", 3, 1, (640, 480)) != key
    shutil.copy(faces / "camera.jpg", faces / "rocket.jpg")  # same name, another photo
    assert render_key(faces / "scene.toml", 3, 0, (640, 480)) != key
