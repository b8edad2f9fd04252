"""``picker detector train``: the whole training recipe of a model card in one command,
from random initialisation, resumable across its stages (:mod:`picker.detection.stages`).

Stages, on the same ``--data``:

1. ``pretrain``: the backbone learns the classes as a crop classifier
   (:mod:`picker.detection.pretrain`); from scratch as a detector its box head gave every
   block a uniform class score for ~1400 steps. Output ``OUT/checkpoint_pretrain.pt``.
2. ``detector``: the Faster R-CNN from that backbone (:mod:`picker.detection.train`):
   it finds the blocks.
3. ``refine``: the detector again from stage 2's last checkpoint, at a third of the rate
   with the box head at the full rate (stage 2 holds it at a tenth, see
   :func:`picker.detection.train._optimizer`), on a new epoch order (seed + 1). Its boxes
   fit tighter: measured on the held-out seed 9001, 712 refine steps took a detector from
   mAP@0.5 0.982 (13 blocks missed) to 0.995 (5 missed), class stage unchanged. It trains
   in ``OUT/refine/`` and its weights and card then replace stage 2's in ``OUT``.
4. ``classifier``: the class stage names each box from a crop of the frame
   (:mod:`picker.detection.classifier`): the box head's 7x7 RoI features at stride 16-32
   are too coarse for the silhouettes (88 % named right, class-agnostic AP 0.998), so the
   class stage is kept rather than the box head naming the blocks.

Each stage seeds itself and starts from files on disk, so the same seed gives the same
weights on the CPU, stopped and resumed or not. The defaults are the recipe that remade
``models/blocks`` (its card gives the command and each stage's time).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from picker.detection.card import WEIGHTS, read_card, write_card
from picker.detection.distributed import Dist, barrier, device_for, from_env
from picker.detection.errors import ModelCardError
from picker.detection.pretrain import PretrainOptions, pretrain
from picker.detection.stages import STATE, Stage, run_stages
from picker.detection.train import CHECKPOINT, TrainOptions, _training_data, train
from picker.detection.train_card import hardware_name
from picker.detection.train_classifier import CHECKPOINT as CLS_CHECKPOINT
from picker.detection.train_classifier import ClassifierOptions, train_classifier
from picker.fileio import atomic_write_bytes, atomic_write_text

STAGES = ("pretrain", "detector", "refine", "classifier")
PRETRAINED = "checkpoint_pretrain.pt"  # the pre-trained backbone (not shipped)
PRETRAIN_RUN = "checkpoint_pretrain_run.pt"  # pre-training's state, for resuming
REFINE_DIR = "refine"  # the refine stage's own run (checkpoint, card); not shipped


def refine_defaults() -> TrainOptions:
    """The refine stage's options: 712 steps at lr 3e-4, the box head at the full rate."""
    return TrainOptions(lr=3e-4, head_lr_scale=1.0, steps=712, seed=1)


@dataclass
class RecipeOptions:
    """The stages to run and each one's options (``max_steps`` of each stops it early)."""

    stages: tuple[str, ...] = STAGES
    pretrain: PretrainOptions = field(default_factory=PretrainOptions)
    detector: TrainOptions = field(default_factory=TrainOptions)
    refine: TrainOptions = field(default_factory=refine_defaults)
    classifier: ClassifierOptions = field(default_factory=ClassifierOptions)


def run_recipe(
    data_paths: list[str | Path],
    out: str | Path,
    opts: RecipeOptions,
    resume: bool = False,
    command: str = "",
) -> dict[str, Any]:
    """Run the recipe's stages into ``out``; the card at the end (``stopped`` and the
    stage's name instead when a ``max_steps`` stopped one: ``resume`` continues).

    Raises:
        DatasetError: unreadable data, or no labelled box in it.
        ModelCardError: ``resume`` with nothing to resume in ``out``.
    """
    out = Path(out)
    _training_data(data_paths)  # refused before any stage: no labelled box, unreadable
    d = from_env(want_cuda=device_for(Dist(), opts.detector.device).type == "cuda")
    if resume and not (out / STATE).is_file():
        _legacy_state(out, opts, command, d.main)
    stages = [
        Stage(name, functools.partial(_run_stage, name, data_paths, out, opts, command))
        for name in STAGES
        if name in opts.stages
    ]
    t0 = time.perf_counter()
    state = run_stages(out, stages, resume, command, write=d.main, barrier=lambda: barrier(d))
    if state.get("stopped"):
        return {"stopped": state["stopped"], "out": str(out)}
    if not (out / "model.json").is_file():  # pre-training alone: no detector, no card
        return {"recipe": {"stages": state["done"]}}
    card = read_card(out)
    card["command"] = state["command"]
    card["history"] = [state["command"], *state.get("resumed_with", [])]
    card["recipe"] = {
        "stages": state["done"],
        "seconds": round(sum(r.get("seconds", 0) for r in state["done"].values()), 1),
        "seconds_this_run": round(time.perf_counter() - t0, 1),
        "hardware": hardware_name(torch.device(opts.detector.device or "cpu")),
    }
    if d.main:
        write_card(out, card)
    barrier(d)
    return card


def _legacy_state(out: Path, opts: RecipeOptions, command: str, write: bool) -> None:
    """A detector-only run from before the recipe (``checkpoint.pt``, no ``stages.json``)
    resumed: recorded as its detector stage in progress.

    Raises:
        ModelCardError: no checkpoint of that kind either.
    """
    if opts.stages != ("detector",) or not (out / CHECKPOINT).is_file():
        where = out / (CHECKPOINT if "detector" in opts.stages else STATE)
        raise ModelCardError(where, "no checkpoint to resume from")
    import json

    first = (
        read_card(out).get("training", {}).get("command", command)
        if (out / "model.json").is_file()
        else command
    )
    state: dict[str, Any] = {
        "command": first,
        "resumed_with": [],
        "done": {},
        "current": "detector",
    }
    if write:
        atomic_write_text(out / STATE, json.dumps(state, indent=1) + "\n")


def _pretrain(data_paths, out: Path, opts: RecipeOptions, resume: bool, command: str) -> dict:
    """Stage 1: the backbone pre-trained on crops, into ``OUT/checkpoint_pretrain.pt``."""
    popts = replace(opts.pretrain, checkpoint=str(out / PRETRAIN_RUN))
    out.mkdir(parents=True, exist_ok=True)
    resume = resume and (out / PRETRAIN_RUN).is_file()
    return pretrain(data_paths, out / PRETRAINED, popts, command, resume=resume)


def _detector(data_paths, out: Path, opts: RecipeOptions, resume: bool, command: str) -> dict:
    """Stage 2: the detector, from the pre-trained backbone (and any ``init`` after it)."""
    d = opts.detector
    inits = [] if d.init is None else [d.init] if isinstance(d.init, str) else list(d.init)
    if "pretrain" in opts.stages:
        inits = [str(out / PRETRAINED), *inits]
    dopts = replace(d, init=inits or None)
    resume = resume and (out / CHECKPOINT).is_file()
    card = train(data_paths, out, dopts, resume=resume, command=command)
    tr = card["training"]
    # the training's own seconds count every run of a resumed stage, not just the last
    return {
        "steps": tr["steps"],
        "stopped": tr["steps"] < tr["total_steps"],
        "seconds": tr["seconds"],
    }


def _refine(data_paths, out: Path, opts: RecipeOptions, resume: bool, command: str) -> dict:
    """Stage 3: the detector refined from stage 2's checkpoint in ``OUT/refine``; its
    weights and card (stage 2's training kept in it as ``training.detector_stage``) then
    replace stage 2's in ``OUT``."""
    work = out / REFINE_DIR
    ropts = replace(opts.refine, init=str(out / CHECKPOINT))
    resume = resume and (work / CHECKPOINT).is_file()
    first = read_card(out) if (out / "model.json").is_file() else {}
    before = first.get("training", {})
    card = train(data_paths, work, ropts, resume=resume, command=command)
    d = from_env()  # the group of the stages before (joined once)
    if d.main:
        atomic_write_bytes(out / WEIGHTS, (work / WEIGHTS).read_bytes())
        shipped = read_card(work) | {"name": first.get("name", out.name)}
        if "detector_stage" not in shipped.get("training", {}):
            shipped["training"]["detector_stage"] = before.get("detector_stage", before)
        write_card(out, shipped)
    barrier(d)  # every rank reads OUT's new card in the class stage
    tr = card["training"]
    return {
        "steps": tr["steps"],
        "stopped": tr["steps"] < tr["total_steps"],
        "seconds": tr["seconds"],
    }


def _classifier(data_paths, out: Path, opts: RecipeOptions, resume: bool, command: str) -> dict:
    """Stage 3: the class stage, into ``OUT/classifier.pt``."""
    resume = resume and (out / CLS_CHECKPOINT).is_file()
    report = train_classifier(data_paths, out, opts.classifier, resume, command)
    report = {k: v for k, v in report.items() if k in ("steps", "val_accuracy", "seconds")}
    return report | {"stopped": report["steps"] < opts.classifier.steps}


def _run_stage(
    name: str, data_paths, out: Path, opts: RecipeOptions, command: str, resume: bool
) -> dict:
    return _STAGE_FUNCS[name](data_paths, out, opts, resume, command)


_STAGE_FUNCS = {
    "pretrain": _pretrain,
    "detector": _detector,
    "refine": _refine,
    "classifier": _classifier,
}
