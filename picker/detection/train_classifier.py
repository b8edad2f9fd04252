"""Training the class stage (:mod:`picker.detection.classifier`) on labelled boxes.

Every labelled, not-ignored box is a sample. Each step draws a batch and cuts each crop
with jitter that covers what the detector's boxes do (centre +-8 % of the side, side
x0.89-1.13), any quarter turn plus up to +-12 deg, a mirror, a coarser resolution (a
quarter of the crops), and brightness, contrast, greyscale and channel-order changes (the
animals' colours are random in the scene, the silhouette is the class). Validation: every
10th image's boxes, cut without jitter. Train on images at the camera's full size (e.g.
``picker detector dataset --image-size 640x480``): the detector cuts its crops from frames.

Deterministic on the CPU for a given seed, thread count and data: the init comes from
``torch.manual_seed(seed)`` and step k's batch and jitter from ``(seed, k)``, so a resumed
run (``checkpoint_classifier.pt`` in the model folder) continues the same sequence.
The result is ``classifier.pt`` in the model folder, and a ``classifier`` section in its
card.
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.nn import functional as F

from picker.detection.card import check_state, read_card, read_torch_file, write_card
from picker.detection.classifier import (
    ClassifierConfig,
    CropClassifier,
    box_region,
    crop_affine,
    patches_to_tensor,
    warp_crop,
)
from picker.detection.data import LabelledSet, check_classes, load_datasets
from picker.detection.distributed import (
    Dist,
    barrier,
    digests,
    from_env,
    sync_buffers,
    wrap,
)
from picker.detection.errors import DatasetError, ModelCardError
from picker.detection.progress import Progress
from picker.detection.tensors import read_record
from picker.detection.train import lr_factor
from picker.detection.train_card import hardware_name
from picker.fileio import atomic_write_bytes

CLASSIFIER = "classifier.pt"
CHECKPOINT = "checkpoint_classifier.pt"


@dataclass
class ClassifierOptions:
    steps: int = 4000
    batch_size: int = 128
    lr: float = 2e-3
    weight_decay: float = 5e-4
    warmup_steps: int = 100
    label_smoothing: float = 0.05
    seed: int = 0
    eval_every: int = 500
    checkpoint_minutes: float = 3.0
    threads: int = 1
    max_steps: int | None = None  # stop early (smoke tests, time boxes)
    progress: bool = True
    init: str | None = None  # start from these class-stage weights (a classifier.pt)


@dataclass
class CropSet:
    """Per labelled box: the region its crops are cut from, the box in it, the class."""

    regions: list[np.ndarray]
    boxes: np.ndarray  # N x 4, region px
    labels: np.ndarray  # (N,) int64


def collect(
    data: LabelledSet, cfg: ClassifierConfig, every: int = 10, progress: bool = False
) -> tuple[CropSet, CropSet]:
    """(training, validation) boxes of ``data``: every ``every``-th image validates.

    Only each box's region is kept (:func:`box_region`), not whole images.
    """
    index = {c: i for i, c in enumerate(cfg.classes)}
    parts: list[tuple[list, list, list]] = [([], [], []), ([], [], [])]
    bar = Progress(len(data.images), "crops", unit="img") if progress else None
    for i, rec in enumerate(data.images):
        anns = [a for a in rec.annotations if not a.ignore]
        if bar:
            bar.update(1)
        if not anns:
            continue
        img = read_record(rec)
        regions, boxes, labels = parts[int(i % every == every - 1)]
        for a in anns:
            region, rbox = box_region(img, np.array(a.box, float), cfg)
            regions.append(region)
            boxes.append(rbox)
            labels.append(index[a.label])
    if bar:
        bar.close()
    return tuple(  # type: ignore[return-value]  # two CropSets
        CropSet(r, np.array(b, float).reshape(-1, 4), np.array(lb, np.int64)) for r, b, lb in parts
    )


def jittered_batch(
    crops: CropSet, idx: np.ndarray, cfg: ClassifierConfig, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Augmented crops (B x 3 x k x k RGB [0, 1]) and labels of the samples ``idx``."""
    k = cfg.crop
    out = np.empty((len(idx), k, k, 3), np.uint8)
    for j, i in enumerate(idx):
        region = crops.regions[i]
        x0, y0, x1, y1 = crops.boxes[i]
        w, h = x1 - x0, y1 - y0
        s = max(w, h)
        cx = (x0 + x1) / 2 + rng.uniform(-0.08, 0.08) * s
        cy = (y0 + y1) / 2 + rng.uniform(-0.08, 0.08) * s
        f = math.exp(rng.uniform(-0.12, 0.12))
        box = np.array([cx - f * w / 2, cy - f * h / 2, cx + f * w / 2, cy + f * h / 2])
        angle = int(rng.integers(4)) * math.pi / 2 + math.radians(rng.uniform(-12, 12))
        flip = bool(rng.random() < 0.5)
        if rng.random() < 0.25:  # a coarser camera, or a block further away
            n = region.shape[0]
            m = max(int(n * rng.uniform(0.35, 0.7)), 4)
            small = cv2.resize(region, (m, m), interpolation=cv2.INTER_AREA)
            region = cv2.resize(small, (n, n), interpolation=cv2.INTER_LINEAR)
        out[j] = warp_crop(region, crop_affine(box, k, cfg.margin, angle, flip), k)
    x = out.astype(np.float32)
    a = rng.uniform(0.75, 1.25, (len(idx), 1, 1, 1))
    b = rng.uniform(-20, 20, (len(idx), 1, 1, 1))
    x = np.clip((x - 128) * a + 128 + b, 0, 255)
    grey = rng.random(len(idx)) < 0.1
    x[grey] = x[grey].mean(axis=3, keepdims=True)
    for q in np.flatnonzero(rng.random(len(idx)) < 0.3):
        x[q] = x[q][..., rng.permutation(3)]
    t = torch.from_numpy(np.ascontiguousarray(x[..., ::-1])).permute(0, 3, 1, 2).div_(255.0)
    return t.float(), torch.from_numpy(crops.labels[idx])


@torch.no_grad()
def accuracy(model: CropClassifier, crops: CropSet, batch: int = 256) -> float:
    """Share of ``crops`` named right, each cut plainly from its box (as at inference)."""
    model.eval()
    k, hits = model.cfg.crop, 0
    for s in range(0, len(crops.labels), batch):
        sel = range(s, min(s + batch, len(crops.labels)))
        patches = np.stack(
            [
                warp_crop(crops.regions[i], crop_affine(crops.boxes[i], k, model.cfg.margin), k)
                for i in sel
            ]
        )
        x = patches_to_tensor(patches).to(next(model.parameters()).device)
        pred = model(x).argmax(1).cpu().numpy()
        hits += int((pred == crops.labels[list(sel)]).sum())
    model.train()
    return hits / max(len(crops.labels), 1)


def save_classifier(path: Path, model: CropClassifier, report: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(
        {"config": model.cfg.as_dict(), "state_dict": model.state_dict(), "report": report}, buf
    )
    atomic_write_bytes(path, buf.getvalue())


def load_classifier(path: str | Path) -> CropClassifier:
    """The class stage stored at ``path`` (``classifier.pt``), in eval mode.

    Raises:
        ModelCardError: unreadable, not finite, or weights that do not fit their config.
    """
    path = Path(path)
    what = "picker class-stage weights"
    blob = read_torch_file(path, what)
    try:
        model = CropClassifier(ClassifierConfig.from_dict(blob["config"]))
        model.load_state_dict(check_state(path, blob.get("state_dict")))
    except (KeyError, RuntimeError, ValueError, TypeError, IndexError) as e:
        raise ModelCardError(
            path, f"not a {what} file: {type(e).__name__}: {str(e).partition(chr(10))[0]}"
        ) from None
    return model.eval()


def train_classifier(
    data_paths: list[str | Path],
    model_dir: str | Path,
    opts: ClassifierOptions,
    resume: bool = False,
    command: str = "",
) -> dict[str, Any]:
    """Train the class stage of the detector in ``model_dir`` on the merged datasets.

    The classes are the detector's (its card); the weights go to ``model_dir/classifier.pt``
    and the card gets a ``classifier`` section (command, seed, steps, time, accuracy).

    Raises:
        ModelCardError: ``model_dir`` has no detector card.
        DatasetError: unreadable data, or a class the detector does not have.
    """
    model_dir = Path(model_dir)
    card = read_card(model_dir)
    ckpt_path = model_dir / CHECKPOINT
    if resume and not ckpt_path.is_file():  # before the crops are cut
        raise ModelCardError(ckpt_path, "no checkpoint to resume from")
    classes = tuple(card["classes"])
    data = load_datasets(data_paths)
    check_classes(data, classes, data_paths[0])
    torch.set_num_threads(opts.threads)
    torch.manual_seed(opts.seed)
    init = _init_model(Path(opts.init), classes) if opts.init else None
    cfg = init.cfg if init is not None else ClassifierConfig(classes=classes)
    model = CropClassifier(cfg)
    if init is not None and not resume:
        model.load_state_dict(init.state_dict())
    d = from_env()
    device = torch.device("cuda", d.local_rank) if d.backend == "nccl" else torch.device("cpu")
    model.to(device)  # before the optimiser: a resumed state follows its parameters
    optim = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    train_set, val_set = collect(data, cfg, progress=opts.progress and d.main)
    if len(train_set.labels) == 0:
        raise DatasetError(data_paths[0], "no labelled (not ignored) boxes to train on")
    step, seconds, history = 0, 0.0, list[dict[str, Any]]()
    if resume:
        step, seconds, history, command = _resume(ckpt_path, model, optim, command)
    run: dict[str, Any] = {"step": step, "seconds": seconds, "history": history, "command": command}
    run = _loop(model, wrap(model, d, device), optim, train_set, val_set, opts, run, d, model_dir)
    model.cpu()
    report = {
        "command": run["command"],
        "seed": opts.seed,
        "init": opts.init,
        "steps": run["step"],
        "batch_size": opts.batch_size,
        "crops_train": len(train_set.labels),
        "crops_val": len(val_set.labels),
        "val_accuracy": run["history"][-1]["val_accuracy"] if run["history"] else None,
        "history": run["history"],
        "seconds": round(run["seconds"], 1),
        "hardware": hardware_name(device),
        "data": _provenance(data),
        "config": cfg.as_dict(),
    }
    if d.active:
        report["distributed"] = {"world_size": d.world, "backend": d.backend}
        report["distributed"]["state_digests"] = digests(model, d)
    if d.main:
        save_classifier(model_dir / CLASSIFIER, model, report)
        card = read_card(model_dir)
        card["classifier"] = report | {"weights_bytes": (model_dir / CLASSIFIER).stat().st_size}
        write_card(model_dir, card)
    barrier(d)  # written before any rank goes on
    return report


def _loop(model, ddp, optim, train_set, val_set, opts, run: dict, d: Dist, model_dir: Path) -> dict:
    """Train from ``run["step"]`` to the end (or ``max_steps``), validating and writing
    checkpoints (rank 0); the run's state after, every rank's BatchNorm statistics rank 0's."""
    step, history, command = run["step"], run["history"], run["command"]
    stop = opts.steps if opts.max_steps is None else min(opts.steps, opts.max_steps)
    bar = (
        Progress(stop, "classifier", unit="step", start=step) if opts.progress and d.main else None
    )
    t0, t_ckpt, ema = time.perf_counter() - run["seconds"], time.perf_counter(), None
    model.train()
    while step < stop:
        value = _step(ddp, model.cfg, optim, train_set, opts, step, d)
        step += 1
        ema = value if ema is None else 0.95 * ema + 0.05 * value
        if bar:
            bar.update(1, f"loss {ema:.3f} {bar.rate * opts.batch_size * d.world:.0f} crops/s")
        due = step % opts.eval_every == 0 or step == stop
        if due and d.main:
            history.append({"step": step, "val_accuracy": round(accuracy(model, val_set), 4)})
            if bar:
                bar.stream.write(f"\nstep {step}: val accuracy {history[-1]['val_accuracy']}\n")
        if due or time.perf_counter() - t_ckpt > 60 * opts.checkpoint_minutes:
            if d.main:
                seconds = time.perf_counter() - t0
                _checkpoint(model_dir / CHECKPOINT, model, optim, step, seconds, history, command)
            t_ckpt = time.perf_counter()
    if bar:
        bar.close()
    sync_buffers(model, d)
    return {
        "step": step,
        "seconds": time.perf_counter() - t0,
        "history": history,
        "command": command,
    }


def _step(
    model: torch.nn.Module,
    cfg: ClassifierConfig,
    optim: torch.optim.Optimizer,
    crops: CropSet,
    opts: ClassifierOptions,
    step: int,
    d: Dist,
) -> float:
    """One optimiser step on step ``step``'s batch (drawn from (seed, step), and the rank
    when there are several processes: each draws its own); its loss."""
    n = len(crops.labels)
    rng = np.random.default_rng([opts.seed, step, *([d.rank] if d.active else [])])
    idx = rng.choice(n, opts.batch_size, replace=n < opts.batch_size)
    x, y = jittered_batch(crops, idx, cfg, rng)
    dev = next(model.parameters()).device
    for g in optim.param_groups:
        g["lr"] = opts.lr * lr_factor(step, opts.steps, opts.warmup_steps, floor=0.02)
    loss = F.cross_entropy(model(x.to(dev)), y.to(dev), label_smoothing=opts.label_smoothing)
    optim.zero_grad(set_to_none=True)
    loss.backward()
    optim.step()
    return float(loss.detach())


def _resume(path: Path, model: CropClassifier, optim, command: str) -> tuple[int, float, list, str]:
    """Load a checkpoint into ``model`` and ``optim`` and the torch RNG; (step, seconds,
    history, the command that started the run)."""
    ckpt = read_torch_file(path, "picker class-stage checkpoint")
    model.load_state_dict(ckpt["model"])
    optim.load_state_dict(ckpt["optim"])
    torch.set_rng_state(ckpt["torch_rng"])
    return ckpt["step"], ckpt["seconds"], ckpt["history"], ckpt.get("command", command)


def _init_model(path: Path, classes: tuple[str, ...]) -> CropClassifier:
    """The initial class stage (``opts.init``), checked to be of the detector's classes.

    Raises:
        ModelCardError: unreadable, or of other classes.
    """
    other = load_classifier(path)
    if other.cfg.classes != classes:
        raise ModelCardError(
            path, f"initial class stage has classes {list(other.cfg.classes)}, not {list(classes)}"
        )
    return other


def _provenance(data: LabelledSet) -> list[dict[str, Any]]:
    return [{k: s.get(k) for k in ("command", "seed", "n") if k in s} for s in data.sources]


def _checkpoint(path: Path, model, optim, step, seconds, history, command) -> None:
    buf = io.BytesIO()
    torch.save(
        {
            "model": model.state_dict(),
            "optim": optim.state_dict(),
            "step": step,
            "seconds": seconds,
            "history": history,
            "command": command,
            "torch_rng": torch.get_rng_state(),
        },
        buf,
    )
    atomic_write_bytes(path, buf.getvalue())
