"""The inference API: ``Detector.load(models/NAME)`` then ``detect(frame)``.

Frames of any size are resized to the model's input size (area interpolation, as the
training images were made) for the Faster R-CNN, which finds the blocks class-agnostically
(:mod:`picker.detection.inference`); the class stage, where the model folder has one
(:mod:`picker.detection.classifier`), names each box from a crop of the frame itself.
Boxes come back in the frame's pixels, scored objectness x p(class); those below the score
threshold are dropped.

Usage (an illustration, not run)::

        det = Detector.load("models/blocks")
        for d in det.detect(frame):   # frame: BGR uint8 H x W x 3, or a picker Frame
            print(d.label, d.score, d.box_px)
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from picker.detection.card import check_card, load_weights, read_card, write_card
from picker.detection.classifier import CropClassifier
from picker.detection.data import check_classes, load_datasets
from picker.detection.detection import Detection
from picker.detection.errors import DatasetError, ModelCardError
from picker.detection.evaluate import Prediction, evaluate, write_worst
from picker.detection.inference import Boxes, agnostic_detections
from picker.detection.model import ModelConfig, build_model
from picker.detection.tensors import read_image, read_record, to_tensor
from picker.detection.train_classifier import CLASSIFIER, load_classifier
from picker.errors import OutputError
from picker.fileio import check_folder
from picker.paths import resolve

#: Lowest score of a class hypothesis kept for evaluation (torchvision's default, 0.01).
EVAL_MIN_SCORE = 0.01
#: Symmetries of each crop the class stage averages over (see ``CropClassifier.probabilities``).
CLASS_VIEWS = 8


class Detector:
    """A trained detector; build with :meth:`load`."""

    def __init__(
        self,
        model: torch.nn.Module,
        cfg: ModelConfig,
        score_threshold: float = 0.5,
        nms_iou: float = 0.5,
        card: dict[str, Any] | None = None,
        classifier: CropClassifier | None = None,
        class_views: int = CLASS_VIEWS,
    ) -> None:
        self.model = model.eval()
        self.cfg = cfg
        self.score_threshold = score_threshold
        self.nms_iou = nms_iou
        self.card = card or {}
        self.classifier = classifier.eval() if classifier is not None else None
        self.class_views = class_views

    @property
    def classes(self) -> tuple[str, ...]:
        return self.cfg.classes

    @property
    def input_size(self) -> tuple[int, int]:
        return self.cfg.input_size

    @staticmethod
    def load(
        path: str | Path,
        score_threshold: float = 0.5,
        nms_iou: float = 0.5,
        class_views: int = CLASS_VIEWS,
    ) -> Detector:
        """Load ``path`` (a model folder with model.pt and model.json).

        A ``classifier.pt`` in the folder (``picker detector train-classifier``) names the
        boxes; without one the box head does.

        Raises:
            ModelCardError: missing files, or weights (detector or class stage) whose
                classes or input size differ from their model card's.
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
                folder / "model.pt",
                f"weights do not fit the model: {str(e).strip().splitlines()[-1].strip()}",
            ) from None
        classifier = None
        if (folder / CLASSIFIER).is_file():
            classifier = load_classifier(folder / CLASSIFIER)
            if classifier.cfg.classes != cfg.classes:
                raise ModelCardError(
                    folder / CLASSIFIER,
                    f"class stage has classes {list(classifier.cfg.classes)} but the detector "
                    f"{list(cfg.classes)}",
                    key="classes",
                )
        return Detector(model, cfg, score_threshold, nms_iou, card, classifier, class_views)

    def _found(self, frame: Any, min_objectness: float) -> tuple[Boxes, np.ndarray, np.ndarray]:
        """(agnostic boxes of at least ``min_objectness``, their boxes in frame px, N x C
        class probabilities).

        The class stage cuts its crops from the frame at its own size, not from the
        network's (smaller) input: more of the glyph in a small box.
        """
        image = np.asarray(getattr(frame, "image", frame))
        t, sx, sy = to_tensor(image, self.cfg.input_size)
        found = agnostic_detections(self.model, [t], min_objectness, nms_iou=self.nms_iou)[0]
        boxes = found.boxes / np.array([sx, sy, sx, sy])
        if self.classifier is None or len(boxes) == 0:
            return found, boxes, found.class_probs
        return found, boxes, self.classifier.probabilities(image, boxes, self.class_views)

    @torch.no_grad()
    def detect(self, frame: Any) -> list[Detection]:
        """Blocks in one frame (BGR uint8 H x W x 3, or anything with ``.image``), best
        first: one detection per block, ``score`` = objectness x p(its class)."""
        # score <= objectness: boxes below the threshold are not worth naming
        found, boxes, probs = self._found(frame, self.score_threshold)
        out = []
        for box, obj, p in zip(boxes, found.objectness, probs, strict=True):
            k = int(np.argmax(p))
            score = float(obj * p[k])
            if score >= self.score_threshold:
                box_px = (float(box[0]), float(box[1]), float(box[2]), float(box[3]))
                out.append(Detection(box_px, self.cfg.classes[k], score))
        return sorted(out, key=lambda d: -d.score)

    @torch.no_grad()
    def hypotheses(self, frame: Any) -> Prediction:
        """For evaluation: every box with each class whose score (objectness x p(class))
        is at least :data:`EVAL_MIN_SCORE`, best first, in frame pixels."""
        found, boxes, probs = self._found(frame, EVAL_MIN_SCORE)
        scores = found.objectness[:, None] * probs
        i, k = np.nonzero(scores >= EVAL_MIN_SCORE)
        order = np.argsort(-scores[i, k], kind="stable")
        i, k = i[order], k[order]
        return Prediction(boxes[i].reshape(-1, 4), [self.cfg.classes[c] for c in k], scores[i, k])


def evaluate_weights(
    weights: str | Path,
    data_paths: Sequence[str | Path],
    out: str | Path | None = None,
    record: bool = False,
    class_views: int = CLASS_VIEWS,
) -> dict[str, Any]:
    """Evaluate a model folder on datasets (see :func:`picker.detection.evaluate.evaluate`).

    Args:
        weights: model folder.
        data_paths: datasets, merged.
        out: write the worst images (ground truth beside predictions) here.
        record: add the figures to the model card as its ``evaluation`` (the previous
            card kept as ``model.json.bak``; ``card_backup`` in the result).
        class_views: crop symmetries the class stage averages over.

    Raises:
        DatasetError: the data has a class the model does not, or no images; or, to
            record, no box that counts.
    """
    if out is not None:
        check_folder(out, what="--out")
    det = Detector.load(weights, score_threshold=0.0, class_views=class_views)
    data = load_datasets(data_paths)
    check_classes(data, det.classes, data_paths[0])
    if not data.images:
        raise DatasetError(data_paths[0], "no images to evaluate on")
    scored = sum(1 for im in data.images for a in im.annotations if not a.ignore)
    if record and scored == 0:
        raise DatasetError(
            data_paths[0],
            "no boxes that count (all ignored or none): its mAP would be no figure to record",
        )
    preds = [det.hypotheses(read_record(rec)) for rec in data.images]
    res = evaluate(data, preds, det.classes)
    res["data"] = " ".join(str(p) for p in data_paths)  # as --data takes them
    res["weights"] = str(weights)
    res["class_views"] = class_views if det.classifier is not None else None
    res["data_info"] = [
        {k: s.get(k) for k in ("command", "seed", "n") if k in s} for s in data.sources
    ]
    if out is not None:
        res["worst_images"] = [str(p) for p in write_worst(out, data, preds)]
    if record:
        folder = resolve(weights, "models")
        card = read_card(folder)
        card["evaluation"] = {k: v for k, v in res.items() if k != "worst_images"}
        res["card_backup"] = str(write_card(folder, card, backup=True))
    return res


def predict_files(
    weights: str | Path, images: Sequence[str | Path], out: str | Path, score: float = 0.5
) -> list[tuple[Path, Path, list[Detection]]]:
    """Detect in image files and write each with its boxes drawn into ``out``.

    Returns:
        (image, drawn image written, its detections) per image.

    Raises:
        OutputError: ``out`` cannot be written, or two images share a name (``a/x.png``
            and ``b/x.jpg`` would both be drawn to ``OUT/x_detections.png``).
    """
    import cv2

    from picker.detection.evaluate import draw
    from picker.fileio import atomic_write_bytes

    out = check_folder(out, what="--out")
    drawn_from: dict[Path, Path] = {}
    for p in map(Path, images):  # before any work: two inputs, one drawing
        drawn = out / f"{p.stem}_detections.png"
        if drawn in drawn_from:
            raise OutputError(
                f"--out {out}: {drawn_from[drawn]} and {p} would both be drawn to {drawn}"
            )
        drawn_from[drawn] = p
    det = Detector.load(weights, score_threshold=score)
    results = []
    for p in map(Path, images):
        img = read_image(p)
        dets = det.detect(img)
        pred = Prediction(
            np.array([d.box_px for d in dets], float).reshape(-1, 4),
            [d.label for d in dets],
            np.array([d.score for d in dets], float),
        )
        ok, buf = cv2.imencode(".png", draw(img, None, pred, score))
        drawn = Path(out) / f"{p.stem}_detections.png"
        atomic_write_bytes(drawn, buf.tobytes())
        results.append((p, drawn, dets))
    return results
