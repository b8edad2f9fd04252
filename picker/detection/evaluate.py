"""Detector evaluation: COCO mAP (pycocotools), per-class AP, and the class confusion of
matched boxes; plus images of the worst predictions beside the ground truth.

Matching for the confusion: predictions with score >= ``score_threshold`` in decreasing
score, each to the unmatched ground-truth box of highest IoU >= 0.5 regardless of class;
``class_accuracy`` is the share of matched boxes given the right class.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from picker.detection.data import ImageRecord, LabelledSet
from picker.detection.tensors import read_record, to_tensor


@dataclass
class Prediction:
    """Detections in one image, in the image file's pixels."""

    boxes: np.ndarray  # N x 4 (x0, y0, x1, y1)
    labels: list[str]
    scores: np.ndarray  # (N,)


@torch.no_grad()
def predict_records(
    model: torch.nn.Module,
    records: list[ImageRecord],
    classes: tuple[str, ...],
    input_size: tuple[int, int],
    batch: int = 8,
) -> list[Prediction]:
    """Run the network (eval mode) on image files; boxes scaled back to file pixels."""
    was_training = model.training
    model.eval()
    out: list[Prediction] = []
    for i in range(0, len(records), batch):
        chunk = records[i : i + batch]
        tensors, scales = [], []
        for rec in chunk:
            t, sx, sy = to_tensor(read_record(rec), input_size)
            tensors.append(t)
            scales.append((sx, sy))
        for res, (sx, sy) in zip(model(tensors), scales, strict=True):
            b = res["boxes"].numpy().astype(float) / [sx, sy, sx, sy]
            out.append(
                Prediction(
                    b.reshape(-1, 4),
                    [classes[int(k) - 1] for k in res["labels"]],
                    res["scores"].numpy().astype(float),
                )
            )
    model.train(was_training)
    return out


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in a (N x 4) with every box in b (M x 4), N x M."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / (area_a[:, None] + area_b[None, :] - inter)


def _match(rec: ImageRecord, pred: Prediction, thr: float) -> tuple[list, int, int, int]:
    """(matched (gt label, predicted label) pairs, misses, false positives, detections
    forgiven for lying on an ignored box) of one image."""
    gts = [a for a in rec.annotations if not a.ignore]
    ign = np.array([a.box for a in rec.annotations if a.ignore], float).reshape(-1, 4)
    gb = np.array([a.box for a in gts], float).reshape(-1, 4)
    keep = np.flatnonzero(pred.scores >= thr)
    keep = keep[np.argsort(-pred.scores[keep])]
    iou = iou_matrix(pred.boxes[keep], gb)
    iou_ign = iou_matrix(pred.boxes[keep], ign)
    used = np.zeros(len(gts), bool)
    pairs, fp, forgiven = [], 0, 0
    for r, k in enumerate(keep):
        cand = np.where(used, -1.0, iou[r]) if len(gts) else np.zeros(0)
        j = int(np.argmax(cand)) if len(cand) else -1
        if j >= 0 and cand[j] >= 0.5:
            used[j] = True
            pairs.append((gts[j].label, pred.labels[k]))
        elif len(ign) and iou_ign[r].max() >= 0.3:
            forgiven += 1
        else:
            fp += 1
    return pairs, int((~used).sum()), fp, forgiven


def evaluate(
    data: LabelledSet,
    preds: list[Prediction],
    classes: tuple[str, ...],
    score_threshold: float = 0.5,
) -> dict:
    """COCO metrics and the confusion of matched boxes.

    Returns:
        JSON-ready dict: ``map50``, ``map50_95``, ``per_class_ap`` (AP@0.5 per class name,
        None for a class absent from the set), ``class_accuracy``, ``confusion``
        ({true: {predicted: count}}), ``images``, ``boxes`` (that count), ``misses``,
        ``false_positives`` (both at ``score_threshold``), ``ignored_boxes`` (COCO
        ``iscrowd``, VOC ``difficult``: blocks too hidden or cut to name; finding one is
        no true positive, missing one no miss), ``ignored_detections`` (detections on
        them, not counted as false positives), ``score_threshold``.
    """
    cat = {c: i + 1 for i, c in enumerate(classes)}
    gt_doc = _ground_truth(data, classes, cat)
    map50, map50_95, per_class = _coco_ap(gt_doc, preds, classes, cat)
    confusion = {c: dict.fromkeys(classes, 0) for c in classes}
    misses = fps = forgiven = 0
    for rec, p in zip(data.images, preds, strict=True):
        pairs, m, f, g = _match(rec, p, score_threshold)
        misses += m
        fps += f
        forgiven += g
        for t, q in pairs:
            confusion[t][q] += 1
    matched = sum(sum(r.values()) for r in confusion.values())
    correct = sum(confusion[c][c] for c in classes)
    crowd = sum(1 for a in gt_doc["annotations"] if a["iscrowd"])
    return {
        "map50": round(map50, 4),
        "map50_95": round(map50_95, 4),
        "per_class_ap": {c: (None if v is None else round(v, 4)) for c, v in per_class.items()},
        "class_accuracy": round(correct / matched, 4) if matched else None,
        "confusion": confusion,
        "images": len(data.images),
        "boxes": len(gt_doc["annotations"]) - crowd,
        "misses": misses,
        "false_positives": fps,
        "ignored_boxes": crowd,
        "ignored_detections": forgiven,
        "score_threshold": score_threshold,
    }


def _ground_truth(data: LabelledSet, classes: tuple[str, ...], cat: dict[str, int]) -> dict:
    """The set as a pycocotools ground-truth document (ignored boxes as ``iscrowd``)."""
    gt_doc: dict[str, Any] = {
        "images": [
            {"id": i + 1, "width": im.width, "height": im.height}
            for i, im in enumerate(data.images)
        ],
        "annotations": [],
        "categories": [{"id": cat[c], "name": c} for c in classes],
    }
    for i, im in enumerate(data.images):
        for a in im.annotations:
            x0, y0, x1, y1 = a.box
            gt_doc["annotations"].append(
                {
                    "id": len(gt_doc["annotations"]) + 1,
                    "image_id": i + 1,
                    "category_id": cat[a.label],
                    "bbox": [x0, y0, x1 - x0, y1 - y0],
                    "area": (x1 - x0) * (y1 - y0),
                    "iscrowd": int(a.ignore),
                }
            )
    return gt_doc


def _coco_ap(
    gt_doc: dict, preds: list[Prediction], classes: tuple[str, ...], cat: dict[str, int]
) -> tuple[float, float, dict[str, float | None]]:
    """(mAP@0.5, mAP@[.5:.95], AP@0.5 per class or None) by pycocotools; 0 and None
    where there is nothing to score."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    dets = [
        {
            "image_id": i + 1,
            "category_id": cat[lab],
            "bbox": [float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1])],
            "score": float(s),
        }
        for i, p in enumerate(preds)
        for b, lab, s in zip(p.boxes, p.labels, p.scores, strict=True)
    ]
    map50 = map50_95 = 0.0
    per_class: dict[str, float | None] = {c: None for c in classes}
    n_boxes = sum(1 for a in gt_doc["annotations"] if not a["iscrowd"])
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO()
        gt.dataset = gt_doc
        gt.createIndex()
        if dets and n_boxes:
            dt = gt.loadRes(dets)
            ev = COCOeval(gt, dt, "bbox")
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
            map50_95, map50 = float(ev.stats[0]), float(ev.stats[1])
            prec = ev.eval["precision"][0, :, :, 0, -1]  # IoU .5, all recalls, K, all areas
            for k, c in enumerate(classes):
                col = prec[:, k]
                has_gt = any(
                    a["category_id"] == cat[c] and not a["iscrowd"] for a in gt_doc["annotations"]
                )
                per_class[c] = float(col[col > -1].mean()) if has_gt and (col > -1).any() else None
    return map50, map50_95, per_class


def draw(image: np.ndarray, rec: ImageRecord | None, pred: Prediction, thr: float) -> np.ndarray:
    """The image with ground truth (green; ignored grey) and predictions (red, with labels)."""
    img = image.copy()
    if rec is not None:
        for a in rec.annotations:
            x0, y0, x1, y1 = (int(round(v)) for v in a.box)
            cv2.rectangle(img, (x0, y0), (x1, y1), (150, 150, 150) if a.ignore else (0, 200, 0))
    for b, lab, s in zip(pred.boxes, pred.labels, pred.scores, strict=True):
        if s < thr:
            continue
        x0, y0, x1, y1 = (int(round(v)) for v in b)
        cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 255))
        cv2.putText(
            img,
            f"{lab} {s:.2f}",
            (x0, max(y0 - 2, 8)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            (0, 0, 255),
            1,
            cv2.LINE_AA,
        )
    return img


def write_worst(
    out: str | Path, data: LabelledSet, preds: list[Prediction], thr: float = 0.5, k: int = 8
) -> list[Path]:
    """Write the ``k`` worst images (misses + false positives + wrong classes, most first),
    each as ground truth (left) beside predictions (right). Returns the files written."""
    from picker.fileio import atomic_write_bytes

    out = Path(out)
    scored = []
    for i, (rec, p) in enumerate(zip(data.images, preds, strict=True)):
        pairs, m, f, _ = _match(rec, p, thr)
        wrong = sum(1 for t, q in pairs if t != q)
        scored.append((m + f + wrong, i))
    scored.sort(key=lambda t: (-t[0], t[1]))
    paths: list[Path] = []
    for rank, (_, i) in enumerate(scored[:k]):
        rec = data.images[i]
        img = read_record(rec)
        empty = Prediction(np.zeros((0, 4)), [], np.zeros(0))
        pair = np.hstack([draw(img, rec, empty, thr), draw(img, None, preds[i], thr)])
        ok, buf = cv2.imencode(".png", pair)
        path = out / f"worst_{rank:02d}_{Path(rec.path).stem}.png"
        atomic_write_bytes(path, buf.tobytes())
        paths.append(path)
    return paths
