"""Training on several processes (issue 17, item 5): ``picker detector train`` under
``torchrun --nproc_per_node 2`` (gloo on the CPU) runs every stage in
DistributedDataParallel; both ranks end with the same weights (the digests each rank
reports equal the digest of the weights written), and only rank 0 writes checkpoints,
weights and the card."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from picker.detection.card import load_weights
from picker.detection.distributed import from_env, state_digest
from picker.detection.make_dataset import render_dataset
from picker.detection.model import build_model
from picker.detection.train_classifier import load_classifier
from picker.paths import data_path

WORKER = Path(__file__).parent / "_ddp_worker.py"


def test_two_gloo_ranks_end_with_the_same_weights_and_one_writer(tmp_path: Path) -> None:
    data = tmp_path / "data"
    # seed 2's first four images hold 8 labelled blocks
    render_dataset(data_path("sim", "default.toml"), 4, 2, data, progress=False, command="t")
    out, logs = tmp_path / "m", tmp_path / "logs"
    logs.mkdir()
    args = ["detector", "train", "--data", str(data), "--out", str(out), "--seed", "3"]
    args += ["--pretrain-steps", "2", "--pretrain-batch", "8", "--epochs", "1"]
    args += ["--batch-size", "1", "--val-fraction", "0", "--input-size", "160x120"]
    args += ["--refine-steps", "2", "--classifier-steps", "2", "--classifier-batch", "8"]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    env = dict(os.environ, OMP_NUM_THREADS="1", CUDA_VISIBLE_DEVICES="")
    p = subprocess.run(
        [*cmd, str(WORKER), str(logs), *args], env=env, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert len(p.stdout.strip().splitlines()) == 1  # one summary, from rank 0
    assert "Grad strides" not in p.stderr  # DDP's false alarm on depthwise kernels
    card = json.loads((out / "model.json").read_text())
    ddp = card["training"]["distributed"]
    assert (ddp["world_size"], ddp["backend"]) == (2, "gloo")
    assert "1 threads x 2 processes (gloo))" in (out / "README.md").read_text()
    cfg, state = load_weights(out)
    model = build_model(cfg)
    model.load_state_dict(state)
    assert ddp["state_digests"] == [state_digest(model)] * 2  # rank 1's = the weights written
    cls = card["classifier"]["distributed"]
    assert cls["state_digests"] == [state_digest(load_classifier(out / "classifier.pt"))] * 2
    # 4 images, a global batch of 2 (1 per rank): 2 steps an epoch
    assert card["training"]["steps"] == 2 and card["recipe"]["stages"]["pretrain"]["steps"] == 2
    written = {r: (logs / f"rank{r}.txt").read_text().split() for r in (0, 1)}
    assert written[1] == []  # rank 1 wrote nothing
    names = {Path(w).name for w in written[0]}
    assert {"checkpoint.pt", "checkpoint_classifier.pt", "model.pt", "model.json"} <= names
    # one evaluation in each of the detector and refine stages
    assert sum(Path(w) == out / "checkpoint.pt" for w in written[0]) == 1
    assert sum(Path(w) == out / "refine" / "checkpoint.pt" for w in written[0]) == 1


def test_one_process_without_torchrun(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RANK", raising=False)
    monkeypatch.setenv("WORLD_SIZE", "1")
    d = from_env()
    assert (d.rank, d.world, d.active, d.main) == (0, 1, False, True)
    assert not torch.distributed.is_initialized()


def test_teach_refuses_torchrun(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Every rank would render the same files: teach is one process."""
    from picker.detection.teach import teach
    from picker.errors import PickerError

    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(PickerError, match="runs in one process, not under torchrun"):
        teach("sim/default.toml", "models/blocks", tmp_path / "m", tmp_path / "w")
    assert not (tmp_path / "w").exists()
