"""The class stage: a small CNN that names the block inside each detected box.

Why a second stage: the Faster R-CNN box head pools 7x7 RoI features from the stride-16
and stride-32 maps; a 60 px block is 4 cells wide there, too coarse for the animal
silhouette that tells the classes apart. Class-agnostic, the detector finds the blocks
(AP@0.5 0.998 on the held-out set) but named only 88 % of them right. This network looks at
the pixels: each box is cut square from the detector's input image, resampled to
``crop`` x ``crop`` px, and classified. Nothing is downloaded; it is trained by
``picker detector train-classifier`` on the same labelled images.

Crops are made by one function, :func:`crop_patches`, in training (with jitter) and at
inference (without), so both see the same resampling.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from picker.detection.model import BN_MOMENTUM


@dataclass(frozen=True)
class ClassifierConfig:
    """What fixes the class stage's shape; stored in its weights file and the model card.

    Attributes:
        classes: class names, logit k is ``classes[k]`` (no background class).
        crop: side of the square crop the network sees, px.
        margin: crop side / the box's longer side (context around the block).
        widths: channels of the four stages.
    """

    classes: tuple[str, ...]
    crop: int = 48
    margin: float = 1.2
    widths: tuple[int, int, int, int] = (24, 32, 64, 128)

    def as_dict(self) -> dict[str, Any]:
        return {
            "classes": list(self.classes),
            "crop": self.crop,
            "margin": self.margin,
            "widths": list(self.widths),
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ClassifierConfig:
        w = tuple(int(v) for v in d.get("widths", (24, 32, 64, 128)))
        return ClassifierConfig(
            classes=tuple(str(c) for c in d["classes"]),
            crop=int(d.get("crop", 48)),
            margin=float(d.get("margin", 1.2)),
            widths=w,  # type: ignore[arg-type]  # four stage widths
        )


def crop_affine(
    box: np.ndarray, crop: int, margin: float, angle: float = 0.0, flip: bool = False
) -> np.ndarray:
    """The 2 x 3 map from crop pixels to image pixels of a square window on ``box``.

    The window is centred on the box, ``margin`` times its longer side, turned by ``angle``
    (rad) and mirrored left-right when ``flip``. Pixel centres at integers in both images.

    Example:
        >>> A = crop_affine(np.array([10.0, 20.0, 50.0, 40.0]), 64, 1.2)
        >>> np.allclose(A @ [31.5, 31.5, 1.0], [29.5, 29.5])  # crop centre -> box centre
        True
    """
    x0, y0, x1, y1 = (float(v) for v in box)
    cx, cy = (x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5  # box edges are at half-integers
    s = margin * max(x1 - x0, y1 - y0, 1.0) / crop  # image px per crop px
    c, n = np.cos(angle), np.sin(angle)
    R = s * np.array([[c, -n], [n, c]])
    if flip:
        R = R @ np.diag([-1.0, 1.0])
    half = (crop - 1) / 2
    t = np.array([cx, cy]) - R @ [half, half]
    return np.hstack([R, t[:, None]])


def crop_patches(
    image_bgr: np.ndarray,
    boxes: np.ndarray,
    cfg: ClassifierConfig,
    affines: list[np.ndarray] | None = None,
) -> np.ndarray:
    """Square crops of ``boxes`` (N x 4 px) from one image, N x crop x crop x 3 BGR uint8.

    Bilinear resampling; outside the image the border pixels repeat (blocks cut by it).
    ``affines`` (from :func:`crop_affine`) replace the plain windows, for jittered training
    crops.
    """
    n, k = len(boxes), cfg.crop
    out = np.empty((n, k, k, 3), np.uint8)
    for i in range(n):
        A = affines[i] if affines is not None else crop_affine(boxes[i], k, cfg.margin)
        out[i] = cv2.warpAffine(
            image_bgr,
            A,
            (k, k),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
    return out


def patches_to_tensor(patches: np.ndarray) -> torch.Tensor:
    """N x k x k x 3 BGR uint8 -> N x 3 x k x k RGB float in [0, 1]."""
    rgb = np.ascontiguousarray(patches[..., ::-1])
    return torch.from_numpy(rgb).permute(0, 3, 1, 2).float().div_(255.0)


def _conv(cin: int, cout: int, stride: int) -> list[nn.Module]:
    return [nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(True)]


class CropClassifier(nn.Module):
    """A plain conv net: a stride-2 stem, two stages that each halve the crop, a last
    stage at 1/8 of it, global average pool and a linear layer.

    Input B x 3 x crop x crop RGB in [0, 1]; output B x len(classes) logits. At 48 px and
    the default widths: ~0.27 M parameters, ~18 M multiply-adds per crop (a frame's few
    boxes cost a few ms beside the detector's ~30).
    """

    def __init__(self, cfg: ClassifierConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.widths
        self.features = nn.Sequential(
            *_conv(3, w[0], 2),
            *_conv(w[0], w[1], 1),
            *_conv(w[1], w[1], 2),
            *_conv(w[1], w[2], 1),
            *_conv(w[2], w[2], 2),
            *_conv(w[2], w[3], 1),
            *_conv(w[3], w[3], 1),
        )
        self.drop = nn.Dropout(0.2)
        self.fc = nn.Linear(w[3], len(cfg.classes))
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1))
        for m in self.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.momentum = BN_MOMENTUM

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.features((x - self.mean) / self.std)  # type: ignore[operator]  # registered buffers
        return self.fc(self.drop(f.mean(dim=(2, 3))))

    @torch.no_grad()
    def probabilities(self, image_bgr: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """Class probabilities (N x classes) of the blocks in ``boxes`` (N x 4 px)."""
        if len(boxes) == 0:
            return np.zeros((0, len(self.cfg.classes)))
        x = patches_to_tensor(crop_patches(image_bgr, boxes, self.cfg))
        was = self.training
        self.eval()
        p = torch.softmax(self(x), dim=1).numpy().astype(float)
        self.train(was)
        return p
