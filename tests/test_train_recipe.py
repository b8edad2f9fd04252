"""``picker detector train`` as one recipe (issue 17, item 1): every stage the card needs
(backbone pre-training, detector, its refinement, class stage) from random init in one
command; one seed gives the same weights on the CPU, and a run stopped inside a stage and
resumed (the finished stage skipped, the stopped one continued from its checkpoint) ends
with the same weights as a straight run. A tiny config: a few steps per stage at 160x120."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from picker.cli import main
from picker.detection.make_dataset import render_dataset
from picker.paths import data_path

WEIGHTS = ("model.pt", "classifier.pt", "checkpoint_pretrain.pt", "refine/model.pt")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tiny")
    # seed 2's first four images hold 8 labelled blocks
    render_dataset(data_path("sim", "default.toml"), 4, 2, out, progress=False, command="t")
    return out


def _train(data: Path, out: Path, *extra: str) -> int:
    torch.set_num_threads(1)
    args = ["detector", "train", "--data", str(data), "--out", str(out), "--seed", "3"]
    args += ["--pretrain-steps", "2", "--pretrain-batch", "8", "--epochs", "2"]
    args += ["--batch-size", "2", "--val-fraction", "0", "--input-size", "160x120"]
    args += ["--refine-steps", "2", "--classifier-steps", "2", "--classifier-batch", "8"]
    return main([*args, *extra])


@pytest.fixture(scope="module")
def straight(tiny: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("straight") / "m"
    assert _train(tiny, out) == 0
    return out


def _same(a: Path, b: Path) -> None:
    for name in WEIGHTS:
        sa = torch.load(a / name, weights_only=True)["state_dict"]
        sb = torch.load(b / name, weights_only=True)["state_dict"]
        assert sa.keys() == sb.keys(), name
        for k in sa:
            assert torch.equal(sa[k], sb[k]), (name, k)


def test_one_command_runs_every_stage(straight: Path) -> None:
    card = json.loads((straight / "model.json").read_text())
    stages = card["recipe"]["stages"]
    assert list(stages) == ["pretrain", "detector", "refine", "classifier"]
    assert stages["pretrain"]["steps"] == 2 and stages["detector"]["steps"] == 4
    assert stages["refine"]["steps"] == 2 and stages["classifier"]["steps"] == 2
    # the shipped weights are the refine stage's, from the detector stage's last checkpoint
    assert card["training"]["init"] == str(straight / "checkpoint.pt")
    assert card["training"]["lr"] == 3e-4 and card["training"]["head_lr_scale"] == 1.0
    det = card["training"]["detector_stage"]
    assert det["init"] == [str(straight / "checkpoint_pretrain.pt")]
    assert det["init_pretrain"]["steps"] == 2  # the backbone came from stage 1
    a = torch.load(straight / "model.pt", weights_only=True)["state_dict"]
    b = torch.load(straight / "checkpoint.pt", weights_only=True)["model"]
    assert not all(torch.equal(a[k], b[k]) for k in b)  # refined: not stage 2's weights
    assert card["input_size"] == [160, 120] and card["classifier"]["steps"] == 2
    assert card["command"].startswith("picker detector train --data")
    readme = (straight / "README.md").read_text()
    assert f"Made by one command: `{card['command']}`" in readme
    assert (
        "(stages: pretrain 2 steps, detector 4 steps, refine 2 steps, classifier 2 steps;" in readme
    )
    assert "The class stage, not the box head, names the blocks" in readme
    assert readme.startswith(f"# {straight.name}: ")  # the folder's name, not refine's
    assert "- refined from the detector stage: 4 steps, 2.0 epochs, 8 images" in readme


def test_one_seed_gives_the_same_weights(tiny: Path, straight: Path, tmp_path: Path) -> None:
    assert _train(tiny, tmp_path / "again") == 0
    _same(straight, tmp_path / "again")
    # and the seed matters (the first stage alone shows it)
    assert _train(tiny, tmp_path / "other", "--seed", "4", "--stages", "pretrain") == 0
    a = torch.load(straight / WEIGHTS[2], weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "other" / WEIGHTS[2], weights_only=True)["state_dict"]
    assert not torch.equal(a["backbone.body.0.0.weight"], b["backbone.body.0.0.weight"])


def test_resume_across_a_stage_boundary_matches_a_straight_run(
    tiny: Path, straight: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "m"
    # pre-training (2 steps) finishes; the detector stops at step 3 of 4
    assert _train(tiny, out, "--max-steps", "3") == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["stopped"] == "detector"
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] == 3
    assert not (out / "classifier.pt").exists()
    pre = (out / "checkpoint_pretrain.pt").stat().st_mtime_ns
    assert _train(tiny, out, "--resume") == 0
    assert (out / "checkpoint_pretrain.pt").stat().st_mtime_ns == pre  # not run again
    _same(straight, out)
    card = json.loads((out / "model.json").read_text())
    assert len(card["history"]) == 2 and card["history"][1].endswith("--resume")
    # a stage resumed counts both runs' seconds (the remake's card counted the last only)
    det = card["recipe"]["stages"]["detector"]
    assert det["seconds"] == pytest.approx(card["training"]["detector_stage"]["seconds"], abs=0.1)


def test_bad_stages_and_resume_without_a_recipe_are_one_line_errors(
    tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as e:
        main(["detector", "train", "--data", str(tiny), "--out", "o", "--stages", "detector,x"])
    assert e.value.code == 2
    assert (
        "expected a comma list of pretrain, detector, refine, classifier" in capsys.readouterr().err
    )
    (tmp_path / "m").mkdir()
    rc = main(["detector", "train", "--data", str(tiny), "--out", str(tmp_path / "m"), "--resume"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err[-1].endswith("checkpoint.pt: no checkpoint to resume from"), err
