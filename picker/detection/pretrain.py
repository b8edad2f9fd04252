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
from picker.detection.errors import DatasetError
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
    data_paths: list[str | Path], out: str | Path, opts: PretrainOptions, command: str = ""
) -> dict[str, Any]:
    """Train the crop classifier; write the backbone as ``--init`` weights for training.

    The file holds ``config`` (classes, input size of the detector) and ``state_dict``
    with the features under the detector's names (``backbone.body.N...``).

    Returns:
        {"steps", "train_accuracy" (last 50 steps), "val_accuracy" (held-back 10 %),
        "crops", "seconds"}.

    Raises:
        DatasetError: no labelled box, or fewer training crops than a batch.
    """
    import time

    check_destination(out, what="--out")  # before the minutes of training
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
        init = Path(opts.init)
        blob = read_torch_file(init, "picker detector weights")
        state = check_state(init, blob.get("state_dict", blob.get("model")))
        pre = "backbone.body."
        model.features.load_state_dict(
            {k[len(pre) :]: v for k, v in state.items() if k.startswith(pre)}
        )
    optim = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=1e-4)
    rng = np.random.default_rng([opts.seed, 5])
    bar = Progress(opts.steps, "pretrain", unit="step") if opts.progress else None
    hits: list[float] = []
    t0 = time.perf_counter()
    model.train()
    for step in range(opts.steps):
        f = step / max(opts.steps, 1)
        lr = opts.lr * (min(1.0, (step + 1) / 50) * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * f))))
        for g in optim.param_groups:
            g["lr"] = lr
        idx = rng.choice(tr_idx, opts.batch_size, replace=False)
        x, y = _batch(crops, labels, idx, rng)
        logits = model(x)
        loss = F.cross_entropy(logits, y)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        hits.append(float((logits.argmax(1) == y).float().mean()))
        if bar:
            bar.update(1, f"loss {float(loss):.3f} acc {np.mean(hits[-50:]):.3f}")
    if bar:
        bar.close()
    correct = _correct(model, crops, labels, va_idx)
    cfg = ModelConfig(classes=data.classes)
    state = {f"backbone.body.{k}": v for k, v in model.features.state_dict().items()}
    report = {
        "steps": opts.steps,
        "crops": n,
        "train_accuracy": round(float(np.mean(hits[-50:])), 4),
        "val_accuracy": round(correct / max(len(va_idx), 1), 4),
        "seconds": round(time.perf_counter() - t0, 1),
        "command": command,
        "seed": opts.seed,
        "init": opts.init,
    }
    buf = io.BytesIO()
    torch.save({"config": cfg.as_dict(), "state_dict": state, "pretrain": report}, buf)
    atomic_write_bytes(out, buf.getvalue())
    return report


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
