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
