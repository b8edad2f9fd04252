"""``picker detector teach``: a detector for a scene's own blocks, fine-tuned from trained
weights in minutes.

Stages (resumable, :mod:`picker.detection.stages`): render a training set and a held-out
set of the scene (its classes, its ``[blocks.faces]`` photos, its randomisation); split
the collected frames (``picker detector collect``), every ``collected_every``-th held out;
fine-tune the box finder from ``--from`` with its box predictor resized to the scene's
classes (:mod:`picker.detection.resize`); fine-tune the class stage the same way (its
features kept, its last layer resized); evaluate on the held-out render (and the held-out
collected frames); write the card. The renders are kept in ``work`` and reused by a
later teach of the same scene, seed, count and size.

Why fine-tune both and not only the class stage: the box finder was trained on the shipped
glyphs; a photo face changes what a block looks like inside its fiducial corners, and a
few hundred steps let it see that, while the class stage must learn new silhouettes.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from picker.detection.card import load_weights, read_card, save_weights, write_card
from picker.detection.coco import write_coco
from picker.detection.data import LabelledSet, check_classes, load_dataset
from picker.detection.detector import evaluate_weights
from picker.detection.errors import DatasetError, ModelCardError
from picker.detection.make_dataset import prepare_out, render_dataset
from picker.detection.model import ModelConfig, build_model
from picker.detection.resize import resize_classifier_state, resize_detector_state
from picker.detection.stages import Stage, run_stages
from picker.detection.train import CHECKPOINT, TrainOptions, train
from picker.detection.train_card import hardware_name
from picker.detection.train_classifier import (
    CHECKPOINT as CLS_CHECKPOINT,
)
from picker.detection.train_classifier import (
    CLASSIFIER,
    ClassifierOptions,
    load_classifier,
    save_classifier,
    train_classifier,
)
from picker.errors import PickerError
from picker.fileio import atomic_write_text
from picker.sim.scene import load_scene

RENDER_KEY = "teach_render.json"  # beside a render: what it is (see render_key)
HELDOUT_SEED = 9001  # added to the seed: the held-out render never repeats a training image


@dataclass
class TeachOptions:
    """The recipe of a teach; defaults sized for minutes on a laptop CPU (two cores)."""

    images: int = 300  # rendered training images
    heldout: int = 60  # rendered held-out images
    image_size: tuple[int, int] = (640, 480)  # rendered at the camera's size: the class
    # stage cuts its crops from full frames
    seed: int = 0
    workers: int = 1  # rendering processes
    detector_steps: int = 150
    detector_lr: float = 3e-4
    batch_size: int = 4
    classifier_steps: int = 600
    classifier_lr: float = 1e-3
    classifier_batch: int = 128
    collected_every: int = 5  # every k-th collected frame is held out
    class_views: int = 8  # crop symmetries the class stage averages over in evaluation
    threads: int = 1
    device: str | None = None
    max_steps: int | None = None  # stop a training stage after this many steps (time box)
    progress: bool = True


def check_from(path: str | Path) -> tuple[ModelConfig, dict[str, torch.Tensor], dict[str, Any]]:
    """The ``--from`` model: (its config, weights, card), refused when not a model folder.

    Raises:
        ModelCardError: not a folder, or no readable card and weights in it.
    """
    p = Path(path)
    if not p.is_dir():
        raise ModelCardError(p, "--from: no such model folder (a folder with model.pt)")
    card = read_card(p)
    cfg, state = load_weights(p)
    return cfg, state, card


def teach(
    scene: str | Path,
    source: str | Path,
    out: str | Path,
    work: str | Path,
    collected: list[str | Path] | None = None,
    opts: TeachOptions | None = None,
    resume: bool = False,
    command: str = "",
) -> dict[str, Any]:
    """Teach a detector the classes of ``scene``, starting from the model ``source``.

    Returns:
        The card written to ``out`` (with ``stopped`` set when ``max_steps`` ended a
        stage early: ``resume`` continues it).

    Raises:
        ConfigError: the scene is unreadable or has no classes.
        ModelCardError: ``source`` is not a model folder; ``resume`` with nothing to resume.
        DatasetError: a collected set with a class the scene does not have.
    """
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:  # each rank would render the same files
        raise PickerError("picker detector teach runs in one process, not under torchrun")
    opts = opts or TeachOptions()
    out, work = Path(out), Path(work)
    sc = load_scene(scene)
    classes = tuple(sc.classes)
    from_cfg, from_state, from_card = check_from(source)
    sets = [load_dataset(p) for p in collected or []]
    for p, s in zip(collected or [], sets, strict=True):
        check_classes(s, classes, p)
    torch.set_num_threads(opts.threads)
    paths = _paths(work)
    stages = [
        Stage("render", lambda _: _render(scene, opts.images, opts.seed, paths["train"], opts)),
        Stage("heldout", lambda _: _render(scene, opts.heldout, _hseed(opts), paths["val"], opts)),
        Stage("collected", lambda _: _split_collected(sets, collected or [], classes, paths, opts)),
        Stage("detector", lambda r: _detector(from_cfg, from_state, classes, out, paths, opts, r)),
        Stage("classifier", lambda r: _classifier(source, classes, out, paths, opts, r)),
    ]
    t0 = time.perf_counter()
    state = run_stages(out, stages, resume, command)
    if state.get("stopped"):
        return {"stopped": state["stopped"], "out": str(out)}
    return _finish(out, scene, source, from_card, paths, state, opts, time.perf_counter() - t0)


def _paths(work: Path) -> dict[str, Path]:
    return {
        "train": work / "train",
        "val": work / "heldout",
        "ctrain": work / "collected_train.json",
        "cval": work / "collected_heldout.json",
    }


def _hseed(opts: TeachOptions) -> int:
    return opts.seed + HELDOUT_SEED


def _render(
    scene: str | Path, n: int, seed: int, folder: Path, opts: TeachOptions
) -> dict[str, Any]:
    """Render ``n`` images of ``scene`` into ``folder``, or keep the set there when it is
    this render already (:func:`render_key`: the same scene and photos, seed, count and
    size) and complete."""
    key = render_key(scene, n, seed, opts.image_size)
    try:
        done = json.loads((folder / RENDER_KEY).read_text()) == key
        info = json.loads((folder / "annotations.json").read_text()).get("info", {})
    except (OSError, ValueError):
        done, info = False, {}
    if done and not info.get("interrupted"):
        return {"folder": str(folder), "images": n, "reused": True}
    prepare_out(folder, overwrite=True)
    (folder / RENDER_KEY).unlink(missing_ok=True)
    render_dataset(
        scene,
        n,
        seed,
        folder,
        opts.workers,
        command=f"(picker detector teach: {n} images of {scene}, seed {seed})",
        progress=opts.progress,
        image_size=opts.image_size,
    )
    atomic_write_text(folder / RENDER_KEY, json.dumps(key) + "\n")
    return {"folder": str(folder), "images": n, "reused": False}


def render_key(scene: str | Path, n: int, seed: int, size: tuple[int, int]) -> dict[str, Any]:
    """What makes a render: SHA-256 of the scene file and of its face photos, the seed,
    the count and the image size (a photo replaced under the same name is a new render)."""
    h = hashlib.sha256(Path(scene).read_bytes())
    for cls, photo in load_scene(scene, warn=False).faces:
        h.update(cls.encode() + Path(photo).read_bytes())
    return {"scene": h.hexdigest(), "seed": seed, "n": n, "image_size": list(size)}


def _split_collected(
    sets: list[LabelledSet],
    where: list[str | Path],
    classes: tuple[str, ...],
    paths: dict[str, Path],
    opts: TeachOptions,
) -> dict[str, Any]:
    """Collected frames: every ``collected_every``-th of each set held out, the rest
    trained on; written as two COCO files of the scene's classes."""
    k = opts.collected_every
    train_im = [im for s in sets for i, im in enumerate(s.images) if i % k != k - 1]
    val_im = [im for s in sets for i, im in enumerate(s.images) if i % k == k - 1]
    info = {"collected": [str(p) for p in where]}
    for key, ims in (("ctrain", train_im), ("cval", val_im)):
        paths[key].unlink(missing_ok=True)
        if ims:
            paths[key].parent.mkdir(parents=True, exist_ok=True)
            write_coco(paths[key], LabelledSet(classes, ims), info)
    return {"train": len(train_im), "heldout": len(val_im), "sets": info["collected"]}


def _train_paths(paths: dict[str, Path]) -> list[str | Path]:
    return [paths["train"], *([paths["ctrain"]] if paths["ctrain"].is_file() else [])]


def _detector(
    from_cfg: ModelConfig,
    state: dict[str, torch.Tensor],
    classes: tuple[str, ...],
    out: Path,
    paths: dict[str, Path],
    opts: TeachOptions,
    resume: bool,
) -> dict[str, Any]:
    """Fine-tune the box finder from ``source``, its box predictor resized to ``classes``."""
    cfg = replace(from_cfg, classes=classes)
    init = paths["train"].parent / "init_detector.pt"
    model = build_model(cfg)
    model.load_state_dict(resize_detector_state(state, from_cfg.classes, classes))
    save_weights(init.parent, model, cfg).replace(init)
    topts = TrainOptions(
        steps=opts.detector_steps,
        batch_size=opts.batch_size,
        lr=opts.detector_lr,
        warmup_steps=min(20, max(opts.detector_steps // 5, 1)),
        seed=opts.seed,
        val_fraction=0.0,
        eval_every=max(opts.detector_steps, 1),
        head_lr_scale=1.0,
        init=str(init),
        box_positive_fraction=0.5,
        threads=opts.threads,
        device=opts.device,
        max_steps=opts.max_steps,
        model_config=cfg,
        progress=opts.progress,
    )
    resume = resume and (out / CHECKPOINT).is_file()
    card = train(_train_paths(paths), out, topts, resume, "(stage 'detector' of the command)")
    steps = card["training"]["steps"]
    return {"steps": steps, "stopped": steps < opts.detector_steps}


def _classifier(
    source: str | Path,
    classes: tuple[str, ...],
    out: Path,
    paths: dict[str, Path],
    opts: TeachOptions,
    resume: bool,
) -> dict[str, Any]:
    """Fine-tune the class stage from ``source``'s (random init when it has none)."""
    init = None
    if (Path(source) / CLASSIFIER).is_file():
        old = load_classifier(Path(source) / CLASSIFIER)
        cfg = replace(old.cfg, classes=classes)
        from picker.detection.classifier import CropClassifier

        model = CropClassifier(cfg)
        model.load_state_dict(resize_classifier_state(old.state_dict(), old.cfg.classes, classes))
        init = paths["train"].parent / "init_classifier.pt"
        save_classifier(init, model, {"resized_from": str(Path(source) / CLASSIFIER)})
    copts = ClassifierOptions(
        steps=opts.classifier_steps,
        batch_size=opts.classifier_batch,
        lr=opts.classifier_lr,
        warmup_steps=min(30, max(opts.classifier_steps // 5, 1)),
        seed=opts.seed,
        eval_every=max(opts.classifier_steps, 1),
        threads=opts.threads,
        max_steps=opts.max_steps,
        progress=opts.progress,
        init=str(init) if init else None,
    )
    resume = resume and (out / CLS_CHECKPOINT).is_file()
    report = train_classifier(
        _train_paths(paths), out, copts, resume, "(stage 'classifier' of the command)"
    )
    return {"steps": report["steps"], "stopped": report["steps"] < opts.classifier_steps}


def _finish(
    out: Path,
    scene: str | Path,
    source: str | Path,
    from_card: dict[str, Any],
    paths: dict[str, Path],
    state: dict[str, Any],
    opts: TeachOptions,
    seconds: float,
) -> dict[str, Any]:
    """Evaluate on the held-out render (and collected frames), and write the card."""
    ev = evaluate_weights(out, [paths["val"]], class_views=opts.class_views)
    ev["data"] = f"held-out render ({paths['val']}, seed {_hseed(opts)})"
    ev.pop("weights", None)  # teach rendered and evaluated it: no eval command remakes it
    extra = []
    if paths["cval"].is_file():
        cv = evaluate_weights(out, [paths["cval"]], class_views=opts.class_views)
        extra.append(cv | {"data": str(paths["cval"]), "note": " (held-out collected frames)"})
    card = read_card(out)
    card["evaluation"] = ev
    card["evaluations"] = extra
    card["architecture"] = (
        f"torchvision FasterRCNN, MobileNetV3-small + FPN, fine-tuned from {source}"
    )
    card["command"] = state["command"]
    card["history"] = [state["command"], *state.get("resumed_with", [])]
    card["teach"] = {
        "command": state["command"],
        "resumed_with": state.get("resumed_with", []),
        "from": str(source),
        "from_classes": from_card.get("classes"),
        "scene": str(scene),
        "stages": state["done"],
        "options": {k: v for k, v in vars(opts).items() if k != "progress"},
        "seconds_this_run": round(seconds, 1),
        "seconds": round(sum(r.get("seconds", 0) for r in state["done"].values()), 1),
        "hardware": hardware_name(torch.device(opts.device or "cpu")),
    }
    card.pop("training_note", None)
    write_card(out, card)
    return card


def describe(card: dict[str, Any]) -> dict[str, Any]:
    """The figures a teach prints (JSON)."""
    if "stopped" in card:
        return card
    ev = card["evaluation"]
    return {
        "classes": card["classes"],
        "map50": ev["map50"],
        "class_accuracy": ev["class_accuracy"],
        "images": ev["images"],
        "collected": [
            {k: e[k] for k in ("data", "map50", "class_accuracy", "images")}
            for e in card.get("evaluations", [])
        ],
    }


__all__ = ["TeachOptions", "teach", "describe", "check_from", "DatasetError"]
