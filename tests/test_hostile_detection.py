"""The detector commands under hostile input: damaged model folders, damaged datasets,
numbers at the float extremes, outputs that collide with inputs. Each case is one line
``picker: error: FILE: ...`` naming what is wrong, exit code 2, never a traceback.

Model folders are copies of ``models/blocks`` in a temporary folder (never edited in place).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from picker.cli import main
from picker.paths import data_path

SHIPPED = data_path("models", "blocks")
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model_copy(tmp_path: Path) -> Path:
    dst = tmp_path / "model"
    shutil.copytree(SHIPPED, dst)
    return dst


def _image(path: Path, size: tuple[int, int] = (64, 48)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((size[1], size[0], 3), 128, np.uint8))
    return path


def _one_line_error(capsys: pytest.CaptureFixture[str], rc: int) -> str:
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("picker: error: "), err
    assert "Traceback" not in err
    return lines[0]


def _nan_weights(folder: Path) -> None:
    blob = torch.load(folder / "model.pt", weights_only=True)
    first = next(k for k, v in blob["state_dict"].items() if v.is_floating_point())
    blob["state_dict"][first].view(-1)[0] = float("nan")
    torch.save(blob, folder / "model.pt")


def _wrong_types(folder: Path) -> None:
    (folder / "model.json").write_text(json.dumps({"classes": 5, "input_size": "320x240"}))


DAMAGE: dict[str, tuple[Callable[[Path], None], str]] = {
    "card of wrong types": (_wrong_types, "model.json: classes: expected a list"),
    "card not UTF-8": (
        lambda f: (f / "model.json").write_bytes(b'\xff\xfe{"classes"'),
        "model.json: not UTF-8 text",
    ),
    "card a list": (
        lambda f: (f / "model.json").write_text("[1, 2]"),
        "model.json: expected a JSON object, got list",
    ),
    "card input size of floats": (
        lambda f: (f / "model.json").write_text(
            json.dumps({"classes": ["cat"], "input_size": [320.5, 240]})
        ),
        "model.json: input_size: expected [width, height]",
    ),
    "empty weights": (
        lambda f: (f / "model.pt").write_bytes(b""),
        "model.pt: empty file (0 bytes), not a picker detector weights file",
    ),
    "random weights bytes": (
        lambda f: (f / "model.pt").write_bytes(np.random.default_rng(0).bytes(5000)),
        "model.pt: not a picker detector weights file (5000 bytes)",
    ),
    "truncated weights": (
        lambda f: (f / "model.pt").write_bytes((f / "model.pt").read_bytes()[:20000]),
        "model.pt: not a picker detector weights file (20000 bytes): a damaged or truncated",
    ),
    "NaN in the weights": (_nan_weights, "model.pt: state_dict: tensor backbone."),
    "empty class stage": (
        lambda f: (f / "classifier.pt").write_bytes(b""),
        "classifier.pt: empty file (0 bytes), not a picker class-stage weights file",
    ),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_model_folder_is_one_line_naming_the_file(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    damage, fragment = DAMAGE[case]
    folder = _model_copy(tmp_path)
    damage(folder)
    img = _image(tmp_path / "x.png")
    rc = main(["detector", "predict", str(img), "--weights", str(folder), "--out", str(tmp_path)])
    line = _one_line_error(capsys, rc)
    assert fragment in line, line
    # torch's advice about weights_only=False is for its own users, not ours
    assert "weights_only" not in line and not line.endswith(": ")


def _coco(tmp_path: Path, image: dict | None = None, ann: dict | None = None) -> Path:
    d = tmp_path / "coco"
    _image(d / "images" / "x.jpg")
    im = {"id": 7, "file_name": "x.jpg", "width": 64, "height": 48} | (image or {})
    a = {"id": 3, "image_id": 7, "category_id": 1, "bbox": [10, 5, 20, 10], "iscrowd": 0}
    doc = {
        "images": [im],
        "annotations": [a | (ann or {})],
        "categories": [{"id": 1, "name": "cat"}],
    }
    # json.dumps writes NaN and Infinity, which Python's reader takes back (as other tools do)
    (d / "annotations.json").write_text(json.dumps(doc).replace('"1e400"', "1e400"))
    return d


COCO_CASES = {
    "NaN box": ({}, {"bbox": [float("nan"), 5, 20, 10]}, "annotations[0] (id 3).bbox"),
    "inf box": ({}, {"bbox": [10, 5, float("inf"), 10]}, "not finite"),
    "1e400 box": ({}, {"bbox": [10, 5, "1e400", 10]}, "not finite"),
    "box outside": ({}, {"bbox": [50, 5, 40, 10]}, "lies outside its 64 x 48 image"),
    "negative box": ({}, {"bbox": [-30, 5, 20, 10]}, "lies outside"),
    "empty box": ({}, {"bbox": [10, 5, 0, 10]}, "is empty"),
    "string box": ({}, {"bbox": "10 5 20 10"}, "bbox: expected a list"),
    "bool coordinates": ({}, {"bbox": [True, 5, 20, 10]}, "expected [x, y, w, h]"),
    "iscrowd text": ({}, {"iscrowd": "yes"}, "iscrowd: expected 0 or 1"),
    "zero width": ({"width": 0}, {}, "images[0] (id 7).width/height"),
    "negative height": ({"height": -48}, {}, "image size 64 x -48"),
    "string width": ({"width": "64"}, {}, "expected positive integers"),
    "NaN width": ({"width": float("nan")}, {}, "expected positive integers"),
    "fractional width": ({"width": 64.5}, {}, "expected positive integers"),
}


@pytest.mark.parametrize("case", list(COCO_CASES))
def test_a_damaged_coco_file_names_file_item_field_and_value(case: str, tmp_path: Path) -> None:
    from picker.detection.data import load_dataset
    from picker.detection.errors import DatasetError

    image, ann, fragment = COCO_CASES[case]
    d = _coco(tmp_path, image, ann)
    with pytest.raises(DatasetError) as e:
        load_dataset(d)
    assert str(e.value).startswith(str(d / "annotations.json")), e.value
    assert fragment in str(e.value), e.value


@pytest.mark.parametrize(
    "doc, fragment",
    [
        ([1, 2], "expected a JSON object, got list"),
        ({"images": {}, "categories": []}, "images: expected a list"),
        ({"images": [], "categories": [], "annotations": 5}, "annotations: expected a list"),
        ({"images": [], "categories": [], "info": 5}, "info: expected an object"),
        ({"images": [5], "categories": []}, "images[0]: expected an object"),
        ({"images": [], "categories": [{"id": 1, "name": " "}]}, "categories[0]: an empty name"),
        (
            {"images": [], "categories": [{"id": 1, "name": "cat"}, {"id": 2, "name": "cat"}]},
            "categories[1]: id 2 or name 'cat' given twice",
        ),
        (
            {"images": [], "categories": [{"id": 1, "name": "cat"}, {"id": 1, "name": "dog"}]},
            "given twice",
        ),
        ({"images": [], "categories": [], "annotations": ["x"]}, "expected an object"),
        (
            {
                "images": [{"id": 1, "file_name": "a.json", "width": 9, "height": 9}] * 2,
                "categories": [],
            },
            "image id 1 given twice",
        ),
    ],
)
def test_coco_of_wrong_types_is_an_error_not_a_traceback(
    doc: object, fragment: str, tmp_path: Path
) -> None:
    from picker.detection.coco import read_coco
    from picker.detection.errors import DatasetError

    f = tmp_path / "a.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=rf"^{f}: .*{__import__('re').escape(fragment)}"):
        read_coco(f)


def test_coco_not_utf8_is_an_error(tmp_path: Path) -> None:
    from picker.detection.coco import read_coco
    from picker.detection.errors import DatasetError

    f = tmp_path / "a.json"
    f.write_bytes(b'{"images": "\xff"}')
    with pytest.raises(DatasetError, match="not UTF-8 text"):
        read_coco(f)


VOC = (
    "<annotation><filename>a.jpg</filename><size><width>{w}</width><height>{h}</height>"
    "</size><object><name>cat</name><bndbox><xmin>{x0}</xmin><ymin>2</ymin><xmax>{x1}</xmax>"
    "<ymax>20</ymax></bndbox></object></annotation>"
)


@pytest.mark.parametrize(
    "w, h, x0, x1, fragment",
    [
        ("nan", 48, 1, 20, "size/width: expected a finite number, got 'nan'"),
        ("1e400", 48, 1, 20, "got '1e400'"),
        (64, "inf", 1, 20, "size/height: expected a finite number"),
        (0, 48, 1, 20, "image size 0 x 48"),
        (-64, 48, 1, 20, "expected positive integers"),
        (64.5, 48, 1, 20, "expected positive integers"),
        (64, 48, "nan", 20, "object[0]/bndbox/xmin: expected a finite number"),
        (64, 48, 1, "1e400", "xmax: expected a finite number"),
        (64, 48, 1, 90, "object[0] (cat)/bndbox: box (0, 1, 90, 20) lies outside its 64 x 48"),
        (64, 48, 30, 20, "is empty"),
    ],
)
def test_a_damaged_voc_file_names_file_field_and_value(
    w: object, h: object, x0: object, x1: object, fragment: str, tmp_path: Path
) -> None:
    from picker.detection.data import load_dataset
    from picker.detection.errors import DatasetError

    d = tmp_path / "voc"
    _image(d / "a.jpg")
    (d / "a.xml").write_text(VOC.format(w=w, h=h, x0=x0, x1=x1))
    with pytest.raises(DatasetError) as e:
        load_dataset(d)
    assert str(e.value).startswith(str(d / "a.xml")) and fragment in str(e.value), e.value


def test_merge_refuses_a_nan_box_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--merge`` wrote NaN into annotations.json (which then scored mAP 1.0)."""
    src = _coco(tmp_path, {}, {"bbox": [float("nan"), 5, 20, 10]})
    out = tmp_path / "merged"
    rc = main(["detector", "dataset", "--merge", str(src), "--out", str(out)])
    line = _one_line_error(capsys, rc)
    assert "bbox" in line and "not finite" in line
    assert not (out / "annotations.json").exists()


def test_a_good_set_still_merges_with_finite_json(tmp_path: Path) -> None:
    src = _coco(tmp_path, {}, {"bbox": [0, 0, 64, 48]})  # the whole image: on the edges
    out = tmp_path / "merged"
    assert main(["detector", "dataset", "--merge", str(src), "--out", str(out)]) == 0
    doc = json.loads((out / "annotations.json").read_text())
    assert doc["annotations"][0]["bbox"] == [0, 0, 64, 48]


def _coco_doc(tmp_path: Path, anns: list[dict]) -> Path:
    d = tmp_path / "set"
    _image(d / "images" / "x.jpg", (320, 240))
    doc = {
        "images": [{"id": 1, "file_name": "x.jpg", "width": 320, "height": 240}],
        "annotations": anns,
        "categories": [{"id": 1, "name": "cat"}],
    }
    (d / "annotations.json").write_text(json.dumps(doc))
    return d


def test_eval_refuses_an_empty_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _model_copy(tmp_path)
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"images": [], "categories": [{"id": 1, "name": "cat"}]}))
    card = (folder / "model.json").read_bytes()
    rc = main(["detector", "eval", "--weights", str(folder), "--data", str(empty), "--record"])
    assert "no images to evaluate on" in _one_line_error(capsys, rc)
    assert (folder / "model.json").read_bytes() == card  # no mAP 0.0 recorded


def test_eval_record_refuses_a_set_without_boxes_that_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _model_copy(tmp_path)
    crowd = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 60, 60], "iscrowd": 1}
    d = _coco_doc(tmp_path, [crowd])
    card = (folder / "model.json").read_bytes()
    rc = main(["detector", "eval", "--weights", str(folder), "--data", str(d), "--record"])
    assert "no boxes that count" in _one_line_error(capsys, rc)
    assert (folder / "model.json").read_bytes() == card


def test_eval_record_keeps_the_previous_card(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _model_copy(tmp_path)
    box = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 60, 60], "iscrowd": 0}
    d = _coco_doc(tmp_path, [box])
    before = (folder / "model.json").read_bytes()
    rc = main(["detector", "eval", "--weights", str(folder), "--data", str(d), "--record"])
    out = capsys.readouterr().out
    assert rc == 0
    assert (folder / "model.json.bak").read_bytes() == before
    assert f"previous one kept as {folder / 'model.json.bak'}" in out
    card = json.loads((folder / "model.json").read_text())
    assert card["evaluation"]["images"] == 1 and card["evaluation"]["data"] == str(d)
    # the card says how to remake the figure it now shows
    readme = (folder / "README.md").read_text()
    assert (
        f"- evaluated by: `picker detector eval --weights {folder} --data {d} --record`" in readme
    )


def _render(out: Path, n: int, *extra: str) -> int:
    scene = str(data_path("sim", "default.toml"))
    return main(["detector", "dataset", "--scene", scene, "--n", str(n), "--out", str(out), *extra])


def test_dataset_refuses_a_non_empty_out_and_overwrite_leaves_no_stale_images(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "data"
    assert _render(out, 3, "--image-size", "64x48") == 0
    old = (out / "annotations.json").read_bytes()
    capsys.readouterr()
    line = _one_line_error(capsys, _render(out, 1, "--image-size", "64x48"))
    assert f"--out {out}: folder is not empty" in line and "--overwrite" in line
    assert (out / "annotations.json").read_bytes() == old  # untouched
    assert _render(out, 1, "--image-size", "64x48", "--overwrite") == 0
    assert (out / "annotations.json.bak").read_bytes() == old
    assert sorted(f.name for f in (out / "images").iterdir()) == ["000000.jpg"]
    assert len(json.loads((out / "annotations.json").read_text())["images"]) == 1


def test_merge_refuses_a_non_empty_out(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    box = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 60, 60], "iscrowd": 0}
    src = _coco_doc(tmp_path, [box])
    out = tmp_path / "out"
    out.mkdir()
    (out / "annotations.json").write_text("{}")
    rc = main(["detector", "dataset", "--merge", str(src), "--out", str(out)])
    assert "folder is not empty" in _one_line_error(capsys, rc)
    assert (out / "annotations.json").read_text() == "{}"


def _damaged_images(tmp_path: Path) -> dict[str, Path]:
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 255, (240, 320, 3), np.uint8)
    png = cv2.imencode(".png", noise)[1].tobytes()
    jpg = cv2.imencode(".jpg", noise)[1].tobytes()
    files = {
        "truncated png": (tmp_path / "cut.png", png[: len(png) // 2]),
        "truncated jpeg": (tmp_path / "cut.jpg", jpg[: len(jpg) // 2]),
        "png header then zeros": (tmp_path / "zeros.png", png[:8] + bytes(100)),
        "empty file": (tmp_path / "empty.png", b""),
    }
    for path, data in files.values():
        path.write_bytes(data)
    return {k: p for k, (p, _) in files.items()}


@pytest.mark.parametrize(
    "case", ["truncated png", "truncated jpeg", "png header then zeros", "empty file"]
)
def test_a_damaged_image_is_one_line_with_no_native_warnings(
    case: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """libpng / libjpeg / OpenCV write to file descriptor 2 themselves: capfd sees them."""
    img = _damaged_images(tmp_path)[case]
    out = tmp_path / "drawn"
    rc = main(["detector", "predict", str(img), "--weights", str(SHIPPED), "--out", str(out)])
    line = _one_line_error(capfd, rc)  # type: ignore[arg-type]  # capfd reads like capsys
    assert line.startswith(f"picker: error: {img}: ")
    assert "libpng error: PNG input buffer is incomplete" in line or case != "truncated png"
    assert not out.exists() or not any(out.iterdir())


def test_a_decoder_complaint_about_a_decoded_image_refuses_it(tmp_path: Path) -> None:
    """libjpeg decodes a JPEG whose end is missing (the rest grey) and only warns."""
    from picker.detection.errors import DatasetError
    from picker.detection.tensors import read_image

    noise = np.random.default_rng(2).integers(0, 255, (240, 320, 3), np.uint8)
    jpg = cv2.imencode(".jpg", noise)[1].tobytes()
    f = tmp_path / "cut.jpg"
    f.write_bytes(jpg[: len(jpg) // 2] + b"\xff\xd9")  # cut, then an end-of-image marker
    assert cv2.imread(str(f)) is not None  # OpenCV alone returns pixels for it
    with pytest.raises(DatasetError, match=rf"^{f}: damaged image: .*JPEG"):
        read_image(f)
    good = tmp_path / "good.jpg"
    good.write_bytes(jpg)
    assert read_image(good).shape == (240, 320, 3)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["dataset", "--out", "x", "--seed", "-1"], "--seed: expected 0 to"),  # was a traceback
        (["dataset", "--out", "x", "--n", "1000000000000"], "--n: expected 1 to 10000000"),
        (["dataset", "--out", "x", "--workers", "5000"], "--workers: expected 1 to 64"),
        (["predict", "a.png", "--out", "o", "--score", "nan"], "--score: expected a finite"),
        (["predict", "a.png", "--out", "o", "--score", "50"], "in [0, 1], got 50"),  # percent
        (["train", "--data", "d", "--out", "o", "--lr", "nan"], "--lr: expected a finite"),
        (["train", "--data", "d", "--out", "o", "--lr", "1e400"], "--lr: expected a finite"),
        (["train", "--data", "d", "--out", "o", "--lr", "0"], "in (0, 1], got 0"),
        (["train", "--data", "d", "--out", "o", "--val-fraction", "5"], "--val-fraction"),
        (["train", "--data", "d", "--out", "o", "--cls-weight", "inf"], "--cls-weight"),
        (["train", "--data", "d", "--out", "o", "--box-positive-fraction", "25"], "--box-pos"),
        (["train", "--data", "d", "--out", "o", "--head-lr-scale", "-1"], "--head-lr-scale"),
        (["train-classifier", "--data", "d", "--model", "m", "--lr", "-2e-3"], "--lr"),
        (["pretrain", "--data", "d", "--out", "o.pt", "--threads", "100000"], "--threads"),
        (["eval", "--weights", "m", "--data", "d", "--threads", "0"], "--threads: expected 1"),
        (["train", "--data", "d", "--out", "o", "--batch-size", "1000000000"], "--batch-size"),
        (["train-classifier", "--data", "d", "--model", "m", "--batch-size", "0"], "--batch"),
    ],
)
def test_numbers_at_the_extremes_are_refused_by_the_parser(
    args: list[str], fragment: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as e:
        main(["detector", *args])
    err = capsys.readouterr().err
    assert e.value.code == 2 and fragment in err and "Traceback" not in err, err


def test_predict_refuses_two_images_that_would_draw_to_one_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b = _image(tmp_path / "a" / "x.png"), _image(tmp_path / "b" / "x.jpg")
    out = tmp_path / "drawn"
    rc = main(["detector", "predict", str(a), str(b), "--weights", str(SHIPPED), "--out", str(out)])
    line = _one_line_error(capsys, rc)
    assert f"{a} and {b} would both be drawn to {out / 'x_detections.png'}" in line
    assert not out.exists()


def test_pretrain_checks_its_out_before_training(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "a_folder"
    folder.mkdir()
    box = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 60, 60], "iscrowd": 0}
    d = _coco_doc(tmp_path, [box])
    rc = main(["detector", "pretrain", "--data", str(d), "--out", str(folder), "--steps", "1"])
    assert "is a folder, not a file" in _one_line_error(capsys, rc)


def test_coco_naming_a_missing_image_is_refused_at_load(tmp_path: Path) -> None:
    """Not at the first training step that reaches it."""
    from picker.detection.data import load_dataset
    from picker.detection.errors import DatasetError

    d = _coco(tmp_path)
    (d / "images" / "x.jpg").unlink()
    with pytest.raises(DatasetError, match=r"images\[0\] \(id 7\)\.file_name: image 'x.jpg' not"):
        load_dataset(d)


def test_train_refuses_to_replace_a_model_unless_asked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``train --out models/blocks`` (or ``--init X --out X``) replaced the weights there."""
    folder = _model_copy(tmp_path)
    before = (folder / "model.pt").read_bytes()
    box = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 60, 60], "iscrowd": 0}
    d = _coco_doc(tmp_path, [box])
    rc = main(["detector", "train", "--data", str(d), "--out", str(folder), "--max-steps", "1"])
    line = _one_line_error(capsys, rc)
    assert "holds a trained model (model.pt)" in line and "--overwrite" in line
    # --resume with no checkpoint used to start afresh over the weights there
    args = ["--data", str(d), "--out", str(folder), "--max-steps", "1", "--resume"]
    line = _one_line_error(capsys, main(["detector", "train", *args]))
    assert f"{folder / 'checkpoint.pt'}: no checkpoint to resume from" in line
    assert (folder / "model.pt").read_bytes() == before


def test_train_classifier_resume_needs_a_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _model_copy(tmp_path)
    before = (folder / "classifier.pt").read_bytes()
    box = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 60, 60], "iscrowd": 0}
    d = _coco_doc(tmp_path, [box])
    args = ["--data", str(d), "--model", str(folder), "--max-steps", "1", "--resume"]
    line = _one_line_error(capsys, main(["detector", "train-classifier", *args]))
    assert "checkpoint_classifier.pt: no checkpoint to resume from" in line
    assert (folder / "classifier.pt").read_bytes() == before


def test_labels_for_another_image_size_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Boxes are in the pixels of the declared size: labels made at 640x480 for files
    stored at 320x240 are off by a factor of two."""
    box = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [100, 100, 120, 120], "iscrowd": 0}
    d = _coco_doc(tmp_path, [box])  # the file is 320 x 240
    doc = json.loads((d / "annotations.json").read_text())
    doc["images"][0].update(width=640, height=480)
    (d / "annotations.json").write_text(json.dumps(doc))
    rc = main(["detector", "eval", "--weights", str(SHIPPED), "--data", str(d)])
    line = _one_line_error(capsys, rc)
    assert (
        f"{d / 'images' / 'x.jpg'}: the file is 320 x 240 px but its labels are for 640 x 480"
        in line
    )


def test_pretrain_on_fewer_crops_than_a_batch_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It was numpy's "Cannot take a larger sample than population" traceback."""
    box = {"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 10, 60, 60], "iscrowd": 0}
    d = _coco_doc(tmp_path, [box])
    args = ["--data", str(d), "--out", str(tmp_path / "p.pt"), "--steps", "1"]
    line = _one_line_error(capsys, main(["detector", "pretrain", *args]))
    assert "1 labelled boxes give 2 training crops, fewer than a batch of 64" in line
    assert not (tmp_path / "p.pt").exists()


@pytest.mark.parametrize("images", [0, 1])
def test_train_on_a_set_without_labelled_boxes_is_an_error(
    images: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No image was an IndexError traceback; images without boxes trained a detector of
    nothing."""
    d = _coco_doc(tmp_path, [])
    if images == 0:
        (d / "annotations.json").write_text(
            json.dumps({"images": [], "categories": [{"id": 1, "name": "cat"}]})
        )
    args = ["--data", str(d), "--out", str(tmp_path / "m"), "--max-steps", "1"]
    line = _one_line_error(capsys, main(["detector", "train", *args]))
    assert f"{images} images, no labelled box to train on" in line
    assert not (tmp_path / "m" / "model.pt").exists()
