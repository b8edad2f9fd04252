"""The class layers of trained weights resized to other classes, for fine-tuning
(:mod:`picker.detection.teach`): everything else is kept as it was trained.

Detector (Faster R-CNN box predictor): a class of the same name keeps its rows; a new
class gets the mean of the old classes' rows, its logit's bias lowered by
``log(new / old)`` so that ``1 - p(background)`` (the objectness the detector finds blocks
by, :mod:`picker.detection.inference`) starts about where it was. Class stage
(:class:`picker.detection.classifier.CropClassifier`): same-name rows kept, new rows zero
(its features, which tell silhouettes apart, are what carries over).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

_CLS = "roi_heads.box_predictor.cls_score."
_BOX = "roi_heads.box_predictor.bbox_pred."


def _rows(old: Sequence[str], new: Sequence[str]) -> list[int | None]:
    """For each new class, the index of the old class of that name, else None."""
    return [list(old).index(c) if c in old else None for c in new]


def resize_detector_state(
    state: dict[str, torch.Tensor], old: Sequence[str], new: Sequence[str]
) -> dict[str, torch.Tensor]:
    """The detector's state dict with its box predictor for ``new`` classes.

    Row 0 (background) and the same-name classes are copied; new classes take the mean of
    the old foreground rows (the regression: the mean of the old classes' 4-row blocks).

    Args:
        state: the trained state dict (classes ``old``; label k + 1 is ``old[k]``).
        old: its classes.
        new: the classes of the result.
    """
    out = dict(state)
    rows = _rows(old, new)
    shift = math.log(len(new) / len(old))
    for part in ("weight", "bias"):
        w = state[_CLS + part]
        mean = w[1:].mean(0)
        fresh = [w[0]] + [w[r + 1] if r is not None else mean for r in rows]
        t = torch.stack(fresh).clone()
        if part == "bias":
            for k, r in enumerate(rows):
                if r is None:
                    t[k + 1] -= shift
        out[_CLS + part] = t
        b = state[_BOX + part]
        blocks = b.reshape(len(old) + 1, 4, *b.shape[1:])
        bmean = blocks[1:].mean(0)
        fresh_b = [blocks[0]] + [blocks[r + 1] if r is not None else bmean for r in rows]
        out[_BOX + part] = torch.stack(fresh_b).reshape(-1, *b.shape[1:]).clone()
    return out


def resize_classifier_state(
    state: dict[str, torch.Tensor], old: Sequence[str], new: Sequence[str]
) -> dict[str, torch.Tensor]:
    """The class stage's state dict with its last layer (``fc``) for ``new`` classes:
    same-name rows copied, new rows zero."""
    out = dict(state)
    rows = _rows(old, new)
    for part in ("fc.weight", "fc.bias"):
        w = state[part]
        zero = torch.zeros_like(w[0])
        out[part] = torch.stack([w[r] if r is not None else zero for r in rows]).clone()
    return out
