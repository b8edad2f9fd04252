"""The model card of a detector training run (:mod:`picker.detection.train`): what it was
trained on, how, for how long on what hardware, and how it began (initial weights,
resumes)."""

from __future__ import annotations

import platform
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from picker.detection.card import read_card
from picker.detection.data import LabelledSet
from picker.detection.model import ModelConfig, count_parameters

if TYPE_CHECKING:
    from picker.detection.train import TrainOptions


def hardware_name(device: torch.device) -> str:
    """The GPU's name, or the CPU's model and the torch thread count (for model cards)."""
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"CPU ({name}), {torch.get_num_threads()} threads"


def new_card(
    cfg: ModelConfig, data: LabelledSet, opts: TrainOptions, command: str, model, out: Path
) -> dict:
    """The card of a training run as it starts: classes, config, data provenance, options."""
    return {
        "name": Path(out).name,
        "classes": list(cfg.classes),
        "input_size": list(cfg.input_size),
        "architecture": "torchvision FasterRCNN, MobileNetV3-small + FPN, from scratch",
        "config": cfg.as_dict(),
        "parameters": count_parameters(model),
        "data": [
            {k: s.get(k) for k in ("command", "seed", "n", "scene", "path") if k in s}
            for s in data.sources
        ],
        "training": {
            "command": command,
            "seed": opts.seed,
            "epochs": opts.epochs,
            "batch_size": opts.batch_size,
            "lr": opts.lr,
            "head_lr_scale": opts.head_lr_scale,
            "init": opts.init,
            "reset_head": opts.reset_head,
            "cls_weight": opts.cls_weight,
            "box_positive_fraction": opts.box_positive_fraction,
            "threads": opts.threads,
            "torch": torch.__version__,
        },
        "evaluation": None,
    }


def card_history(
    card: dict, opts: TrainOptions, out: Path, command: str, resumed: bool, init_report: dict | None
) -> None:
    """Add how the weights began to ``card``: the initial weights' training and
    pre-training, or, resumed, the command that started the run and each resume."""
    if opts.init and not resumed:
        first = opts.init if isinstance(opts.init, str) else opts.init[0]
        init_dir = Path(first) if Path(first).is_dir() else Path(first).parent
        if (init_dir / "model.json").is_file():  # how the initial weights were made
            card["training"]["init_training"] = read_card(init_dir).get("training")
    if init_report:
        card["training"]["init_pretrain"] = init_report
    if resumed and (out / "model.json").is_file():
        before = read_card(out).get("training", {})
        card["training"]["command"] = before.get("command", command)
        card["training"]["resumed_with"] = [*before.get("resumed_with", []), command]


def finish_card(card, step, per_epoch, opts, seconds, device, last_eval) -> dict:
    """A copy of ``card`` with the steps, time, hardware and last validation so far."""
    card = dict(card)
    tr = dict(card["training"])
    tr.update(
        steps=step,
        epochs_done=round(step / per_epoch, 2),
        images_seen=step * opts.batch_size,
        seconds=round(seconds, 1),
        hardware=hardware_name(device),
    )
    card["training"] = tr
    if last_eval is not None:
        card["validation"] = last_eval
    return card
