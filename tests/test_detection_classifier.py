"""The detector's class stage and its class-agnostic boxes: crops cut where they should be
(mirrored and turned as asked), training runs end to end and resumes exactly, the shipped
detector's agnostic boxes agree with torchvision's own post-processing, and a class stage
that does not fit its detector is refused."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from picker.detection.classifier import (
    ClassifierConfig,
    CropClassifier,
    box_region,
    crop_affine,
    crop_patches,
    warp_crop,
)
from picker.detection.detector import Detector
from picker.detection.errors import ModelCardError
from picker.detection.evaluate import iou_matrix
from picker.detection.inference import agnostic_detections
from picker.detection.make_dataset import render_dataset
from picker.detection.tensors import to_tensor
from picker.detection.train_classifier import (
    CLASSIFIER,
    ClassifierOptions,
    save_classifier,
    train_classifier,
)
from picker.paths import data_path

SHIPPED = data_path("models", "blocks")
CLASSES = ("cat", "fish", "bird", "turtle")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _marked_square() -> tuple[np.ndarray, np.ndarray]:
    """A white 40 px square with a red top-left quarter on black; its box."""
    img = np.zeros((240, 320, 3), np.uint8)
    img[80:120, 100:140] = 255
    img[80:100, 100:120] = (0, 0, 255)
    return img, np.array([99.5, 79.5, 139.5, 119.5])


# --- crops -------------------------------------------------------------------------------


def test_a_crop_with_no_margin_is_the_box() -> None:
    img, box = _marked_square()
    cfg = ClassifierConfig(CLASSES, crop=40, margin=1.0)
    c = crop_patches(img, box[None], cfg)[0].astype(int)
    assert c.shape == (40, 40, 3)
    assert (c[2:18, 2:18] == (0, 0, 255)).all()  # red stays top left
    assert (c[22:38, 22:38] == 255).all()


@pytest.mark.parametrize(
    ("angle", "flip", "red_at"),
    [(0.0, True, (10, 30)), (math.pi / 2, False, (30, 10)), (math.pi, False, (30, 30))],
)
def test_jitter_mirrors_and_turns_the_crop(angle: float, flip: bool, red_at: tuple) -> None:
    img, box = _marked_square()
    cfg = ClassifierConfig(CLASSES, crop=40, margin=1.0)
    region, rbox = box_region(img, box, cfg)
    c = warp_crop(region, crop_affine(rbox, 40, 1.0, angle, flip), 40).astype(int)
    r, q = red_at
    assert (c[r, q] == (0, 0, 255)).all(), c[r, q]
    assert (c[40 - r, 40 - q] == 255).all()


def test_a_large_box_is_cut_from_a_smoothed_region() -> None:
    """A fine checkerboard in a 200 px box: area-averaged to grey, not aliased stripes."""
    img = np.zeros((480, 640, 3), np.uint8)
    yy, xx = np.mgrid[0:480, 0:640]
    img[(yy + xx) % 2 == 0] = 255
    box = np.array([199.5, 139.5, 399.5, 339.5])
    cfg = ClassifierConfig(CLASSES, crop=48, margin=1.2)
    region, rbox = box_region(img, box, cfg)
    assert region.shape[0] < 1.6 * 1.2 * 200  # averaged down
    c = crop_patches(img, box[None], cfg)[0].astype(float)
    assert abs(c.mean() - 127.5) < 6 and c.std() < 12, (c.mean(), c.std())
    # the box keeps its place: the crop centre is the box centre in the region
    assert np.allclose((rbox[:2] + rbox[2:]) / 2, region.shape[0] / 2 - 0.5, atol=1.0)


def test_margin_adds_context_around_the_box() -> None:
    img, box = _marked_square()
    c = crop_patches(img, box[None], ClassifierConfig(CLASSES, crop=60, margin=1.5))[0]
    assert (c[:8] == 0).all() and (c[-8:] == 0).all()  # black around the square
    assert (c[45, 45] == 255).all()


def test_config_round_trips() -> None:
    cfg = ClassifierConfig(CLASSES, crop=40, margin=1.3, widths=(8, 16, 16, 32))
    assert ClassifierConfig.from_dict(json.loads(json.dumps(cfg.as_dict()))) == cfg
    logits = CropClassifier(cfg)(torch.rand(2, 3, 40, 40))
    assert logits.shape == (2, 4)


# --- training ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("small")
    render_dataset(data_path("sim", "default.toml"), 12, 2, out, progress=False, command="t")
    return out


def _model_dir(tmp_path: Path, name: str) -> Path:
    d = tmp_path / name
    d.mkdir()
    shutil.copy(SHIPPED / "model.json", d / "model.json")
    return d


def _opts(**kw) -> ClassifierOptions:
    base = dict(steps=8, batch_size=8, lr=3e-3, warmup_steps=1, seed=4, eval_every=4)
    base.update(kw)
    return ClassifierOptions(progress=False, threads=1, **base)


def test_training_writes_weights_and_card_and_resumes_exactly(small: Path, tmp_path: Path) -> None:
    a = _model_dir(tmp_path, "straight")
    report = train_classifier([small], a, _opts(), command="picker t")
    assert report["steps"] == 8 and report["crops_train"] >= 8 and report["crops_val"] >= 1
    assert [h["step"] for h in report["history"]] == [4, 8]
    card = json.loads((a / "model.json").read_text())
    assert card["classifier"]["command"] == "picker t"
    assert card["classifier"]["weights_bytes"] == (a / CLASSIFIER).stat().st_size
    assert "class stage" in (a / "README.md").read_text().lower()

    b = _model_dir(tmp_path, "resumed")
    train_classifier([small], b, _opts(max_steps=5), command="picker t")
    train_classifier([small], b, _opts(), resume=True, command="picker t2")
    sa = torch.load(a / CLASSIFIER, weights_only=True)["state_dict"]
    sb = torch.load(b / CLASSIFIER, weights_only=True)["state_dict"]
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def test_training_loss_falls(small: Path) -> None:
    from picker.detection.data import load_datasets
    from picker.detection.train_classifier import collect, jittered_batch

    cfg = ClassifierConfig(CLASSES)
    crops, _ = collect(load_datasets([small]), cfg)
    rng = np.random.default_rng(0)
    x, y = jittered_batch(crops, np.arange(min(16, len(crops.labels))), cfg, rng)
    torch.manual_seed(0)
    model = CropClassifier(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):  # memorise one batch: the gradient path works end to end
        loss = torch.nn.functional.cross_entropy(model(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.3 * losses[0], losses


# --- class-agnostic boxes and loading ------------------------------------------------------


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    from dataclasses import replace

    from picker.detection.config import load_randomisation
    from picker.detection.synth import SynthRenderer
    from picker.sim.scene import load_scene

    path = data_path("sim", "default.toml")
    rand = replace(load_randomisation(path), block_count=(3, 4))
    synth = SynthRenderer(load_scene(path), rand)
    return [synth.sample(77001, i).image for i in range(8)]


def test_agnostic_boxes_cover_torchvision_detections(frames: list[np.ndarray]) -> None:
    det = Detector.load(SHIPPED)
    checked = 0
    for img in frames:
        t, _, _ = to_tensor(img, det.input_size)
        with torch.no_grad():
            stock = det.model.eval()([t])[0]
        ours = agnostic_detections(det.model, [t])[0]
        assert np.all(np.diff(ours.objectness) <= 1e-9)  # best first
        assert np.allclose(ours.class_probs.sum(1), 1.0)
        for box, score in zip(stock["boxes"].numpy(), stock["scores"].numpy(), strict=True):
            if score < 0.5:
                continue
            iou = iou_matrix(box[None].astype(float), ours.boxes)[0]
            j = int(np.argmax(iou))
            # the proposal's objectness is the sum over classes, at least any one of them
            assert iou[j] >= 0.5 and ours.objectness[j] >= score - 1e-5, (iou[j], score)
            checked += 1
    assert checked >= 6


def test_hypotheses_split_each_box_objectness_among_classes(frames: list[np.ndarray]) -> None:
    det = Detector.load(SHIPPED)
    t, _, _ = to_tensor(frames[0], det.input_size)
    ours = agnostic_detections(det.model, [t])[0]
    res = det.hypotheses(frames[0])  # frames are 320x240, the input size: same pixels
    assert np.all(np.diff(res.scores) <= 1e-9) and len(res.scores) >= len(ours.boxes)
    for box, obj in zip(ours.boxes, ours.objectness, strict=True):
        same = np.all(np.isclose(res.boxes, box), axis=1)
        assert 0 < res.scores[same].sum() <= obj + 1e-6
    best = {tuple(d.box_px): (d.label, d.score) for d in det.detect(frames[0])}
    for box, (label, score) in best.items():  # detect keeps each box's top hypothesis
        same = np.all(np.isclose(res.boxes, box), axis=1)
        assert res.labels[int(np.flatnonzero(same)[0])] == label
        assert np.isclose(res.scores[same].max(), score)


def _copy(tmp_path: Path) -> Path:
    dst = tmp_path / "m"
    dst.mkdir()
    for name in ("model.json", "model.pt"):
        shutil.copy(SHIPPED / name, dst / name)
    return dst


def test_a_class_stage_of_other_classes_is_refused(tmp_path: Path) -> None:
    m = _copy(tmp_path)
    other = CropClassifier(ClassifierConfig(("cat", "fish", "bird", "dog")))
    save_classifier(m / CLASSIFIER, other, {})
    with pytest.raises(ModelCardError, match=r"classifier.pt: classes: class stage has classes"):
        Detector.load(m)
    (m / CLASSIFIER).write_bytes(b"not torch")
    with pytest.raises(ModelCardError, match="not a picker class-stage weights file"):
        Detector.load(m)


def test_a_model_without_class_stage_names_boxes_by_its_box_head(tmp_path: Path) -> None:
    det = Detector.load(_copy(tmp_path))
    assert det.classifier is None


def test_eight_views_make_the_class_stage_blind_to_turns_and_mirrors() -> None:
    from picker.detection.classifier import dihedral_views

    x = torch.rand(3, 3, 48, 48)
    views = dihedral_views(x, 8)
    flat = {v.numpy().tobytes() for v in views}
    assert len(flat) == 8  # eight different symmetries of an asymmetric crop
    torch.manual_seed(0)
    model = CropClassifier(ClassifierConfig(CLASSES)).eval()

    def mean_p(t: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.stack([torch.softmax(model(v), 1) for v in dihedral_views(t, 8)]).mean(0)

    turned = torch.rot90(x, 1, dims=(-2, -1)).flip(-1)
    assert torch.allclose(mean_p(x), mean_p(turned), atol=1e-6)
    assert not torch.allclose(torch.softmax(model(x), 1), torch.softmax(model(turned), 1))
    with pytest.raises(ValueError, match="views must be 1 to 8"):
        dihedral_views(x, 9)


def test_data_without_labelled_boxes_is_refused_by_name(small: Path, tmp_path: Path) -> None:
    from picker.detection.errors import DatasetError

    doc = json.loads((small / "annotations.json").read_text())
    for a in doc["annotations"]:
        a["iscrowd"] = 1
    path = small / "all_ignored.json"  # beside the images its file names point to
    path.write_text(json.dumps(doc))
    d = _model_dir(tmp_path, "m")
    try:
        with pytest.raises(DatasetError, match=r"all_ignored.json: no labelled \(not ignored\)"):
            train_classifier([path], d, _opts())
    finally:
        path.unlink()
    assert not (d / CLASSIFIER).exists()
