"""Class-agnostic detections from the Faster R-CNN, named by the class stage.

torchvision's post-processing gives each proposal one box per class, scored by that
class's probability, and NMS runs per class: a block the box head is unsure of (0.45 cat,
0.45 fish) comes out as two boxes under a 0.5 threshold, i.e. as missed. Here each
proposal gives one box, scored by its objectness ``1 - p(background)``, with its box the
class-probability-weighted mean of the per-class regressions; NMS is class-agnostic. The
class comes after, from :class:`picker.detection.classifier.CropClassifier` when the model
has one (else from the box head), and a detection's score is ``objectness * p(class)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F
from torchvision.models.detection import FasterRCNN
from torchvision.ops import clip_boxes_to_image, nms, remove_small_boxes


@dataclass
class Boxes:
    """Class-agnostic detections in one image (network input pixels), best first.

    Attributes:
        boxes: N x 4 (x0, y0, x1, y1).
        objectness: (N,) 1 - p(background).
        class_probs: N x C, the box head's class probabilities given a block (rows sum to 1).
    """

    boxes: np.ndarray
    objectness: np.ndarray
    class_probs: np.ndarray


@torch.no_grad()
def agnostic_detections(
    model: FasterRCNN,
    images: list[torch.Tensor],
    min_objectness: float = 0.01,
    nms_iou: float = 0.5,
    max_detections: int = 50,
) -> list[Boxes]:
    """Run the detector (eval mode) on network inputs (3 x H x W RGB [0, 1] at its size).

    Returns:
        One :class:`Boxes` per image, in the input images' pixels.
    """
    was_training = model.training
    model.eval()
    sizes = [tuple(t.shape[-2:]) for t in images]
    image_list, _ = model.transform(images)
    features = model.backbone(image_list.tensors)
    proposals, _ = model.rpn(image_list, features)
    rh = model.roi_heads
    x = rh.box_head(rh.box_roi_pool(features, proposals, image_list.image_sizes))
    logits, regression = rh.box_predictor(x)
    per_class = rh.box_coder.decode(regression, proposals)  # sum(N) x (C + 1) x 4
    probs = F.softmax(logits, -1)
    out = []
    start = 0
    for props, size, orig in zip(proposals, image_list.image_sizes, sizes, strict=True):
        n = len(props)
        p = probs[start : start + n]
        b = per_class[start : start + n, 1:]
        start += n
        fg = p[:, 1:]
        obj = fg.sum(1)
        w = fg / obj.clamp_min(1e-9)[:, None]
        box = clip_boxes_to_image((w[:, :, None] * b).sum(1), size)
        keep = remove_small_boxes(box, 1.0)
        keep = keep[obj[keep] >= min_objectness]
        keep = keep[nms(box[keep], obj[keep], nms_iou)]
        keep = keep[~spans_others(box[keep])][:max_detections]
        ry, rx = orig[0] / size[0], orig[1] / size[1]
        scale = torch.tensor([rx, ry, rx, ry])
        out.append(
            Boxes(
                (box[keep] * scale).numpy().astype(float).reshape(-1, 4),
                obj[keep].numpy().astype(float),
                w[keep].numpy().astype(float).reshape(-1, fg.shape[1]),
            )
        )
    model.train(was_training)
    return out


def spans_others(boxes: torch.Tensor, inside: float = 0.8) -> torch.Tensor:
    """(N,) bool: boxes (best first) that hold two or more better boxes almost whole.

    NMS keeps a box drawn around two neighbouring blocks (its IoU with each is under 0.5);
    a box with at least ``inside`` of each of two better boxes' areas inside it is that.

    Example:
        >>> b = torch.tensor([[0.0, 0, 10, 10], [20, 0, 30, 10], [0, 0, 30, 10], [5, 0, 15, 10]])
        >>> spans_others(b).tolist()
        [False, False, True, False]
    """
    n = len(boxes)
    if n < 3:
        return torch.zeros(n, dtype=torch.bool)
    lt = torch.max(boxes[:, None, :2], boxes[None, :, :2])
    rb = torch.min(boxes[:, None, 2:], boxes[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)  # n x n
    area = (boxes[:, 2:] - boxes[:, :2]).clamp(min=0).prod(-1)
    held = inter / area.clamp(min=1e-9)[None, :] >= inside  # [i, j]: j lies within i
    better = torch.ones(n, n, dtype=torch.bool).tril(-1)  # [i, j]: j ranks before i
    return (held & better).sum(1) >= 2
