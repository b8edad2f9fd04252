"""Training smoke test: a few steps end to end on freshly rendered images; the loss falls,
and a run stopped and resumed ends with the same weights as one that was not."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from picker.detection.card import load_weights
from picker.detection.make_dataset import render_dataset
from picker.detection.train import TrainOptions, train
from picker.paths import data_path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tiny")
    # seed 2's first four images hold 8 labelled blocks
    render_dataset(data_path("sim", "default.toml"), 4, 2, out, progress=False, command="t")
    return out


def _opts(**kw) -> TrainOptions:
    base = dict(
        epochs=6,
        batch_size=4,
        lr=2e-3,
        warmup_steps=2,
        seed=3,
        val_fraction=0.0,
        eval_every=1000,
        threads=1,
        device="cpu",
        progress=False,
    )
    base.update(kw)
    return TrainOptions(**base)


def test_loss_falls_and_resume_is_exact(tiny: Path, tmp_path: Path) -> None:
    doc = json.loads((tiny / "annotations.json").read_text())
    assert sum(1 for a in doc["annotations"] if not a["iscrowd"]) >= 4

    card = train([tiny], tmp_path / "straight", _opts())
    first, last = card["loss_history"]["first"], card["loss_history"]["last"]
    assert len(first) == 6
    assert np.mean(last[-2:]) < 0.7 * np.mean(first[:2]), (first, last)
    assert card["classes"] == ["cat", "fish", "bird", "turtle"]
    assert card["input_size"] == [320, 240]
    assert card["training"]["steps"] == 6 and card["training"]["seed"] == 3

    train([tiny], tmp_path / "resumed", _opts(max_steps=3))
    train([tiny], tmp_path / "resumed", _opts(), resume=True)
    _, a = load_weights(tmp_path / "straight")
    _, b = load_weights(tmp_path / "resumed")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    card2 = json.loads((tmp_path / "resumed" / "model.json").read_text())
    assert card2["training"]["steps"] == 6
    assert len(card2["training"]["resumed_with"]) == 1


def test_pretrained_backbone_initialises_training(tiny: Path, tmp_path: Path) -> None:
    from picker.detection.pretrain import PretrainOptions, pretrain

    report = pretrain(
        [tiny],
        tmp_path / "pre.pt",
        PretrainOptions(steps=2, batch_size=8, threads=1, progress=False),
    )
    assert report["crops"] >= 8 and report["steps"] == 2
    pre = torch.load(tmp_path / "pre.pt", weights_only=False)["state_dict"]
    key = "backbone.body.0.0.weight"  # the stem convolution
    assert key in pre and not any(k.startswith("roi_heads") for k in pre)
    card = train([tiny], tmp_path / "m", _opts(epochs=1, lr=0.0, init=str(tmp_path / "pre.pt")))
    _, w = load_weights(tmp_path / "m")
    assert torch.equal(w[key], pre[key])
    assert card["training"]["init"] == str(tmp_path / "pre.pt")
