"""The class stage: a small CNN that names the block inside each detected box.

Why a second stage: the Faster R-CNN box head pools 7x7 RoI features from the stride-16
and stride-32 maps; a 60 px block is 4 cells wide there, too coarse for the animal
silhouette that tells the classes apart. Class-agnostic, the detector finds the blocks
(AP@0.5 0.998 on the held-out set) but named only 88 % of them right. This network looks at
the pixels: each box is cut square from the camera frame, resampled to ``crop`` x ``crop``
px, and classified. Nothing is downloaded; it is trained by
``picker detector train-classifier`` on the same labelled images.

Crops are cut the same way in training (with jitter) and at inference (without): the
box's region (:func:`box_region`), then a bilinear warp (:func:`warp_crop`). The detector
cuts them from the camera frame at its full size, not from the network's smaller input,
so a 30 px block at 320x240 is seen by its 60 px at 640x480.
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


#: A stored region's side over the crop window's: room for training jitter (shift, scale,
#: turns) without reading past the region.
REGION = 1.6


def crop_affine(
    box: np.ndarray, crop: int, margin: float, angle: float = 0.0, flip: bool = False
) -> np.ndarray:
    """The 2 x 3 map from crop pixels to image pixels of a square window on ``box``.

    The window is centred on the box, ``margin`` times its longer side, turned by ``angle``
    (rad) and mirrored left-right when ``flip``. Pixel centres at integers in both images,
    so a box's edges are at half-integers (pixel i spans [i - 0.5, i + 0.5]).

    Example:
        >>> A = crop_affine(np.array([10.0, 20.0, 50.0, 40.0]), 64, 1.2)
        >>> np.allclose(A @ [31.5, 31.5, 1.0], [30.0, 30.0])  # crop centre -> box centre
        True
    """
    x0, y0, x1, y1 = (float(v) for v in box)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    s = margin * max(x1 - x0, y1 - y0, 1.0) / crop  # image px per crop px
    c, n = np.cos(angle), np.sin(angle)
    R = s * np.array([[c, -n], [n, c]])
    if flip:
        R = R @ np.diag([-1.0, 1.0])
    half = (crop - 1) / 2
    t = np.array([cx, cy]) - R @ [half, half]
    return np.hstack([R, t[:, None]])


def box_region(
    image_bgr: np.ndarray, box: np.ndarray, cfg: ClassifierConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The square region around ``box`` that its crop is cut from, and the box in it.

    The region spans :data:`REGION` x the crop window, copied pixel for pixel (the image's
    border pixels repeat outside it), then area-averaged down where the window would be
    over twice the crop's side: a large box is cut from a smoothed image rather than
    sampled sparsely (bilinear alone aliases), the same way in training and inference.

    Returns:
        (region BGR uint8, box (x0, y0, x1, y1) in region pixels).
    """
    box = np.asarray(box, float)
    x0, y0, x1, y1 = box
    window = cfg.margin * max(x1 - x0, y1 - y0, 1.0)
    side = REGION * window
    ox = int(np.floor((x0 + x1) / 2 - side / 2))
    oy = int(np.floor((y0 + y1) / 2 - side / 2))
    n = int(np.ceil(side)) + 1
    region = cv2.warpAffine(
        image_bgr,
        np.array([[1.0, 0.0, ox], [0.0, 1.0, oy]]),
        (n, n),
        flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    rbox = box - [ox, oy, ox, oy]
    if window > 2 * cfg.crop:
        m = max(int(round(n * 2 * cfg.crop / window)), 1)
        region = cv2.resize(region, (m, m), interpolation=cv2.INTER_AREA)
        f = m / n
        rbox = (rbox + 0.5) * f - 0.5  # pixel centres: x' + 0.5 = (x + 0.5) f
    return region, rbox


def crop_patches(
    image_bgr: np.ndarray,
    boxes: np.ndarray,
    cfg: ClassifierConfig,
) -> np.ndarray:
    """Square crops of ``boxes`` (N x 4 px) from one image, N x crop x crop x 3 BGR uint8.

    Each is cut (bilinear) from its :func:`box_region`; outside the image the border
    pixels repeat (blocks cut by it).
    """
    out = np.empty((len(boxes), cfg.crop, cfg.crop, 3), np.uint8)
    for i, box in enumerate(boxes):
        region, rbox = box_region(image_bgr, box, cfg)
        out[i] = warp_crop(region, crop_affine(rbox, cfg.crop, cfg.margin), cfg.crop)
    return out


def warp_crop(region: np.ndarray, A: np.ndarray, crop: int) -> np.ndarray:
    """The crop x crop patch of ``region`` that ``A`` (crop px -> region px) names."""
    return cv2.warpAffine(
        region,
        A,
        (crop, crop),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )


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
    the default widths: ~0.29 M parameters, ~18 M multiply-adds per crop (a frame's few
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
    def probabilities(self, image_bgr: np.ndarray, boxes: np.ndarray, views: int = 1) -> np.ndarray:
        """Class probabilities (N x classes) of the blocks in ``boxes`` (N x 4 px).

        ``views`` > 1 averages the probabilities over that many of the square's symmetries
        of each crop (:func:`dihedral_views`): a block looks the same turned or mirrored,
        the network's mistakes are not.
        """
        if len(boxes) == 0:
            return np.zeros((0, len(self.cfg.classes)))
        x = patches_to_tensor(crop_patches(image_bgr, boxes, self.cfg))
        was = self.training
        self.eval()
        logits = self(torch.cat(dihedral_views(x, views)))
        p = torch.softmax(logits, dim=1).view(views, len(boxes), -1).mean(0)
        self.train(was)
        return p.numpy().astype(float)


def dihedral_views(x: torch.Tensor, n: int) -> list[torch.Tensor]:
    """The first ``n`` (1-8) of the eight symmetries of the square, applied to B x C x k x k.

    Order: identity, the two mirrors, the half turn, then the same after a transpose (the
    quarter turns and diagonal mirrors).
    """
    if not 1 <= n <= 8:
        raise ValueError(f"views must be 1 to 8, got {n}")
    t = x.transpose(-1, -2)
    views = [x, x.flip(-1), x.flip(-2), x.flip(-1).flip(-2)]
    views += [t, t.flip(-1), t.flip(-2), t.flip(-1).flip(-2)]
    return views[:n]
