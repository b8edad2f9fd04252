"""Backbone pre-training on block crops: the detector's MobileNetV3-small features learn the
classes as a plain classifier (the classes plus "background") on crops of the labelled
boxes and of random empty places, before the detector is trained on whole images.

Why: trained from scratch as a detector, the network learned where blocks are within a
few hundred steps but, after ~1400 steps, still gave every block a uniform class score; a
crop batch carries a class label in every sample (64 per step against ~6 blocks in a
detector batch). Nothing here is downloaded: the weights come from our own data.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torchvision.models import mobilenet_v3_small

from picker.detection.card import check_state, read_torch_file
from picker.detection.data import LabelledSet, load_datasets
from picker.detection.distributed import Dist, barrier, from_env, sync_buffers, wrap
from picker.detection.errors import DatasetError, ModelCardError
from picker.detection.evaluate import iou_matrix
from picker.detection.model import BN_MOMENTUM, ModelConfig
from picker.detection.progress import Progress
from picker.detection.tensors import read_record
from picker.fileio import atomic_write_bytes, check_destination

CROP = 64  # px, network input side
_PAD = 80  # px, stored crop side (random 64 px windows of it are trained on)


@dataclass
class PretrainOptions:
    steps: int = 600
    batch_size: int = 64
    lr: float = 2e-3
    seed: int = 0
    threads: int = 1  # on a loaded, shared 2-core machine 2 threads ran 0.3 steps/s, 1 ran 5.8
    background_per_image: int = 1
    progress: bool = True
    init: str | None = None  # start from a detector's backbone (model.pt or checkpoint.pt)
    max_steps: int | None = None  # stop early (a time box; ``resume`` continues)
    checkpoint: str | None = None  # the run's state for resuming (None: not saved)
    checkpoint_minutes: float = 3.0


def extract_crops(
    data: LabelledSet, seed: int, background_per_image: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Crops (N x 80 x 80 x 3 BGR uint8) with labels (N,: 0 background, k + 1 class k).

    Each labelled box is cut square around its centre with a 25 % margin; background
    crops are random squares of block size that overlap no box (IoU < 0.05, ignored boxes
    included).
    """
    rng = np.random.default_rng([seed, 99])
    index = {c: i + 1 for i, c in enumerate(data.classes)}
    crops, labels = [], []
    for rec in data.images:
        img = read_record(rec)
        h, w = img.shape[:2]
        padded = cv2_pad(img, 200)
        boxes = np.array([a.box for a in rec.annotations], float).reshape(-1, 4)
        for a in rec.annotations:
            if a.ignore:
                continue
            x0, y0, x1, y1 = a.box
            cx, cy, s = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0) * 1.25
            crops.append(_cut(padded, cx + 200, cy + 200, s))
            labels.append(index[a.label])
        for _ in range(background_per_image):
            s = float(rng.uniform(30, 120))
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            box = np.array([[cx - s / 2, cy - s / 2, cx + s / 2, cy + s / 2]])
            if len(boxes) and iou_matrix(box, boxes).max() >= 0.05:
                continue
            crops.append(_cut(padded, cx + 200, cy + 200, s * 1.25))
            labels.append(0)
    if not crops:
        return np.zeros((0, _PAD, _PAD, 3), np.uint8), np.zeros(0, np.int64)
    return np.stack(crops), np.array(labels, np.int64)


def cv2_pad(img: np.ndarray, p: int) -> np.ndarray:
    import cv2

    return cv2.copyMakeBorder(img, p, p, p, p, cv2.BORDER_REFLECT)


def _cut(img: np.ndarray, cx: float, cy: float, side: float) -> np.ndarray:
    import cv2

    # the 64 px window of the 80 px crop spans ``side``: the crop itself spans 80/64 of it
    half = side * _PAD / CROP / 2
    x0, y0 = int(round(cx - half)), int(round(cy - half))
    x1, y1 = int(round(cx + half)), int(round(cy + half))
    x0, y0 = max(x0, 0), max(y0, 0)
    patch = img[y0 : max(y1, y0 + 1), x0 : max(x1, x0 + 1)]
    return cv2.resize(patch, (_PAD, _PAD), interpolation=cv2.INTER_AREA)


class BackboneClassifier(nn.Module):
    """The detector's backbone (MobileNetV3-small features) + global average pool + linear
    (classes + background): a classifier only in order to pre-train those features. Not
    the class stage (:class:`picker.detection.classifier.CropClassifier`)."""

    def __init__(self, n_classes: int) -> None:
        super().__init__()
        self.features = mobilenet_v3_small(weights=None).features
        for m in self.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.momentum = BN_MOMENTUM
        self.fc = nn.Linear(576, n_classes + 1)
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: B x 3 x 64 x 64 RGB in [0, 1] -> B x (classes + 1) logits."""
        f = self.features((x - self.mean) / self.std)  # type: ignore[operator]  # mean and std are registered buffers
        return self.fc(f.mean(dim=(2, 3)))


def _batch(
    crops: np.ndarray, labels: np.ndarray, idx: np.ndarray, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    out = np.empty((len(idx), CROP, CROP, 3), np.uint8)
    for j, i in enumerate(idx):
        ox, oy = rng.integers(0, _PAD - CROP + 1, 2)
        c = crops[i, oy : oy + CROP, ox : ox + CROP]
        c = np.rot90(c, int(rng.integers(4)))
        out[j] = c[:, ::-1] if rng.random() < 0.5 else c
    x = torch.from_numpy(np.ascontiguousarray(out[..., ::-1])).permute(0, 3, 1, 2).float() / 255
    return x, torch.from_numpy(labels[idx])


def pretrain(
    data_paths: list[str | Path],
    out: str | Path,
    opts: PretrainOptions,
    command: str = "",
    resume: bool = False,
) -> dict[str, Any]:
    """Train the crop classifier; write the backbone as ``--init`` weights for training.

    The file holds ``config`` (classes, input size of the detector) and ``state_dict``
    with the features under the detector's names (``backbone.body.N...``). With
    ``opts.checkpoint`` the run's state is saved there every ``checkpoint_minutes`` and
    when ``max_steps`` stops it; ``resume`` continues from it (the same weights as a run
    not stopped: the batches come from one generator whose state is saved).

    Returns:
        {"steps", "train_accuracy" (last 50 steps), "val_accuracy" (held-back 10 %),
        "crops", "seconds"}; or {"steps", "stopped": True} when ``max_steps`` stopped it.

    Raises:
        DatasetError: no labelled box, or fewer training crops than a batch.
        ModelCardError: ``resume`` without a checkpoint.
    """
    check_destination(out, what="--out")  # before the minutes of training
    ckpt_path = Path(opts.checkpoint) if opts.checkpoint else None
    if resume and (ckpt_path is None or not ckpt_path.is_file()):
        raise ModelCardError(ckpt_path or Path(out), "no pre-training checkpoint to resume from")
    torch.set_num_threads(opts.threads)
    torch.manual_seed(opts.seed)
    data = load_datasets(data_paths)
    crops, labels = extract_crops(data, opts.seed, opts.background_per_image)
    n = len(labels)
    val = np.arange(n) % 10 == 9
    tr_idx, va_idx = np.flatnonzero(~val), np.flatnonzero(val)
    if not (labels > 0).any() or len(tr_idx) < opts.batch_size:  # batches draw without repeats
        raise DatasetError(
            data_paths[0],
            f"{int((labels > 0).sum())} labelled boxes give {len(tr_idx)} training crops, "
            f"fewer than a batch of {opts.batch_size} (--batch-size)",
        )
    model = BackboneClassifier(len(data.classes))
    if opts.init:
        _init_features(model, Path(opts.init))
    d = from_env()
    device = torch.device("cuda", d.local_rank) if d.backend == "nccl" else torch.device("cpu")
    model.to(device)  # before the optimiser: a resumed state follows its parameters
    optim = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=1e-4)
    run: dict[str, Any] = {"step": 0, "seconds": 0.0, "hits": [], "rng": None}
    if resume and ckpt_path is not None:
        run = _resume(ckpt_path, model, optim)
    ckpt_path = ckpt_path if d.main else None  # one rank writes
    sample = (crops, labels, tr_idx)
    run = _loop(model, wrap(model, d, device), optim, sample, opts, run, ckpt_path, d)
    model.cpu()
    barrier(d)
    if run["step"] < opts.steps:
        return {"steps": run["step"], "stopped": True}
    cfg = ModelConfig(classes=data.classes)
    state = {f"backbone.body.{k}": v for k, v in model.features.state_dict().items()}
    report = {
        "steps": opts.steps,
        "crops": n,
        "train_accuracy": round(float(np.mean(run["hits"][-50:])), 4),
        "val_accuracy": round(_correct(model, crops, labels, va_idx) / max(len(va_idx), 1), 4),
        "seconds": round(run["seconds"], 1),
        "command": command,
        "seed": opts.seed,
        "init": opts.init,
    }
    if d.active:
        report["distributed"] = {"world_size": d.world, "backend": d.backend}
    if d.main:
        buf = io.BytesIO()
        torch.save({"config": cfg.as_dict(), "state_dict": state, "pretrain": report}, buf)
        atomic_write_bytes(out, buf.getvalue())
    barrier(d)  # written before any rank reads it
    return report


def _init_features(model: BackboneClassifier, init: Path) -> None:
    """The features from a detector's weights (model.pt or checkpoint.pt)."""
    blob = read_torch_file(init, "picker detector weights")
    state = check_state(init, blob.get("state_dict", blob.get("model")))
    pre = "backbone.body."
    model.features.load_state_dict(
        {k[len(pre) :]: v for k, v in state.items() if k.startswith(pre)}
    )


def _loop(
    model: BackboneClassifier,
    ddp: nn.Module,
    optim: torch.optim.Optimizer,
    sample: tuple[np.ndarray, np.ndarray, np.ndarray],
    opts: PretrainOptions,
    run: dict[str, Any],
    ckpt_path: Path | None,
    d: Dist,
) -> dict[str, Any]:
    """Train from ``run["step"]`` to the end (or ``max_steps``); the run's state after.

    ``sample``: (crops, labels, training indices). Under several processes each rank
    draws its own batches (its generator seeded with its rank too) and DDP averages the
    gradients; every rank ends with rank 0's BatchNorm statistics.
    """
    crops, labels, tr_idx = sample
    rng = np.random.default_rng([opts.seed, 5, *([d.rank] if d.active else [])])
    dev = next(model.parameters()).device
    if run["rng"] is not None:
        rng.bit_generator.state = run["rng"]
    stop = opts.steps if opts.max_steps is None else min(opts.steps, opts.max_steps)
    step, hits = run["step"], list(run["hits"])
    bar = Progress(stop, "pretrain", unit="step", start=step) if opts.progress and d.main else None
    t0, t_ckpt = time.perf_counter() - run["seconds"], time.perf_counter()
    model.train()
    while step < stop:
        f = step / max(opts.steps, 1)
        lr = opts.lr * (min(1.0, (step + 1) / 50) * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * f))))
        for g in optim.param_groups:
            g["lr"] = lr
        idx = rng.choice(tr_idx, opts.batch_size, replace=False)
        x, y = _batch(crops, labels, idx, rng)
        x, y = x.to(dev), y.to(dev)
        logits = ddp(x)
        loss = F.cross_entropy(logits, y)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        step += 1
        hits = [*hits[-49:], float((logits.argmax(1) == y).float().mean())]
        if bar:
            bar.update(
                1,
                f"loss {float(loss.detach()):.3f} acc {np.mean(hits):.3f} "
                f"{bar.rate * opts.batch_size:.0f} crops/s",
            )
        due = time.perf_counter() - t_ckpt > 60 * opts.checkpoint_minutes
        run = {"step": step, "seconds": time.perf_counter() - t0, "hits": hits}
        if ckpt_path is not None and (due or (step == stop < opts.steps)):
            _checkpoint(ckpt_path, model, optim, run | {"rng": rng.bit_generator.state})
            t_ckpt = time.perf_counter()
    if bar:
        bar.close()
    sync_buffers(model, d)
    return {"step": step, "seconds": time.perf_counter() - t0, "hits": hits}


def _checkpoint(path: Path, model, optim, run: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(
        {
            "model": model.state_dict(),
            "optim": optim.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }
        | run,
        buf,
    )
    atomic_write_bytes(path, buf.getvalue())


def _resume(path: Path, model, optim) -> dict[str, Any]:
    """Load a pre-training checkpoint into ``model`` and ``optim``; the run's state."""
    ckpt = read_torch_file(path, "picker pre-training checkpoint")
    model.load_state_dict(ckpt["model"])
    optim.load_state_dict(ckpt["optim"])
    torch.set_rng_state(ckpt["torch_rng"])
    return {k: ckpt[k] for k in ("step", "seconds", "hits", "rng")}


@torch.no_grad()
def _correct(
    model: BackboneClassifier, crops: np.ndarray, labels: np.ndarray, idx: np.ndarray
) -> int:
    """How many of the crops ``idx`` (their central 64 px) the model names right."""
    model.eval()
    correct = 0
    for i in range(0, len(idx), 256):
        sel = idx[i : i + 256]
        x = torch.from_numpy(np.ascontiguousarray(crops[sel, 8:72, 8:72, ::-1]))
        x = x.permute(0, 3, 1, 2).float() / 255
        correct += int((model(x).argmax(1) == torch.from_numpy(labels[sel])).sum())
    return correct
