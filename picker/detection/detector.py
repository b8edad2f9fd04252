"""The inference API: ``Detector.load(models/NAME)`` then ``detect(frame)``.

Frames of any size are resized to the model's input size (area interpolation, as the
training images were made), and boxes come back in the frame's pixels. Detections below
the score threshold are dropped and the rest pass class-wise NMS.

Usage (an illustration, not run)::

        det = Detector.load("models/blocks")
        for d in det.detect(frame):   # frame: BGR uint8 H x W x 3, or a picker Frame
            print(d.label, d.score, d.box_px)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchvision.ops import batched_nms

from picker.detection.card import check_card, load_weights, read_card, write_card
from picker.detection.data import check_classes, load_datasets
from picker.detection.errors import ModelCardError
from picker.detection.evaluate import Prediction, evaluate, predict_records, write_worst
from picker.detection.model import ModelConfig, build_model
from picker.detection.tensors import read_image, to_tensor
from picker.paths import resolve


@dataclass(frozen=True)
class Detection:
    """One detected block: ``box_px`` (x0, y0, x1, y1) in frame pixels, class, score 0-1."""

    box_px: tuple[float, float, float, float]
    label: str
    score: float


class Detector:
    """A trained detector; build with :meth:`load`."""

    def __init__(
        self,
        model: torch.nn.Module,
        cfg: ModelConfig,
        score_threshold: float = 0.5,
        nms_iou: float = 0.5,
        card: dict[str, Any] | None = None,
    ) -> None:
        self.model = model.eval()
        self.cfg = cfg
        self.score_threshold = score_threshold
        self.nms_iou = nms_iou
        self.card = card or {}

    @property
    def classes(self) -> tuple[str, ...]:
        return self.cfg.classes

    @property
    def input_size(self) -> tuple[int, int]:
        return self.cfg.input_size

    @staticmethod
    def load(path: str | Path, score_threshold: float = 0.5, nms_iou: float = 0.5) -> Detector:
        """Load ``path`` (a model folder with model.pt and model.json).

        Raises:
            ModelCardError: missing files, or weights whose classes or input size differ
                from their model card's.
        """
        folder = resolve(path, "models")
        if not folder.is_dir():
            raise ModelCardError(folder, "no such model folder")
        card = read_card(folder)
        cfg, state = load_weights(folder)
        check_card(folder, cfg, card)
        model = build_model(cfg)
        try:
            model.load_state_dict(state)
        except RuntimeError as e:
            raise ModelCardError(
                folder / "model.pt", f"weights do not fit the model: {e}"
            ) from None
        return Detector(model, cfg, score_threshold, nms_iou, card)

    @torch.no_grad()
    def detect(self, frame: Any) -> list[Detection]:
        """Blocks in one frame (BGR uint8 H x W x 3, or anything with ``.image``), best
        first."""
        image = getattr(frame, "image", frame)
        t, sx, sy = to_tensor(np.asarray(image), self.cfg.input_size)
        res = self.model([t])[0]
        return self._post(res, sx, sy)

    def _post(self, res: dict[str, torch.Tensor], sx: float, sy: float) -> list[Detection]:
        keep = res["scores"] >= self.score_threshold
        boxes, scores, labels = res["boxes"][keep], res["scores"][keep], res["labels"][keep]
        idx = batched_nms(boxes, scores, labels, self.nms_iou)
        out = []
        for i in idx.tolist():
            x0, y0, x1, y1 = (float(v) for v in boxes[i])
            out.append(
                Detection(
                    (x0 / sx, y0 / sy, x1 / sx, y1 / sy),
                    self.cfg.classes[int(labels[i]) - 1],
                    float(scores[i]),
                )
            )
        return out


def evaluate_weights(
    weights: str | Path,
    data_paths: Sequence[str | Path],
    out: str | Path | None = None,
    record: bool = False,
) -> dict[str, Any]:
    """Evaluate a model folder on datasets (see :func:`picker.detection.evaluate.evaluate`).

    Args:
        weights: model folder.
        data_paths: datasets, merged.
        out: write the worst images (ground truth beside predictions) here.
        record: add the figures to the model card as its ``evaluation``.

    Raises:
        DatasetError: the data has a class the model does not.
    """
    det = Detector.load(weights, score_threshold=0.0)
    data = load_datasets(data_paths)
    check_classes(data, det.classes, data_paths[0])
    preds = predict_records(det.model, data.images, det.classes, det.input_size)
    res = evaluate(data, preds, det.classes)
    res["data"] = ", ".join(str(p) for p in data_paths)
    res["data_info"] = [
        {k: s.get(k) for k in ("command", "seed", "n") if k in s} for s in data.sources
    ]
    if out is not None:
        res["worst_images"] = [str(p) for p in write_worst(out, data, preds)]
    if record:
        folder = resolve(weights, "models")
        card = read_card(folder)
        card["evaluation"] = {k: v for k, v in res.items() if k != "worst_images"}
        write_card(folder, card)
    return res


def predict_files(
    weights: str | Path, images: Sequence[str | Path], out: str | Path, score: float = 0.5
) -> list[tuple[Path, list[Detection]]]:
    """Detect in image files and write each with its boxes drawn into ``out``."""
    import cv2

    from picker.detection.evaluate import draw
    from picker.fileio import atomic_write_bytes

    det = Detector.load(weights, score_threshold=score)
    results = []
    for p in images:
        p = Path(p)
        img = read_image(p)
        dets = det.detect(img)
        pred = Prediction(
            np.array([d.box_px for d in dets], float).reshape(-1, 4),
            [d.label for d in dets],
            np.array([d.score for d in dets], float),
        )
        ok, buf = cv2.imencode(".png", draw(img, None, pred, score))
        atomic_write_bytes(Path(out) / f"{p.stem}_detections.png", buf.tobytes())
        results.append((p, dets))
    return results
