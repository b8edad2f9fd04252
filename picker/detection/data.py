"""Labelled image sets in memory, whatever file format they came from, and merging them.

Boxes are (x0, y0, x1, y1) in pixels of the image file, x right and y down; ``ignore``
marks a box that is neither a miss nor a false positive (COCO ``iscrowd``, VOC
``difficult``) and is left out of training.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from picker.detection.errors import DatasetError


@dataclass
class Annotation:
    box: tuple[float, float, float, float]
    label: str
    ignore: bool = False


@dataclass
class ImageRecord:
    path: Path
    width: int
    height: int
    annotations: list[Annotation] = field(default_factory=list)


@dataclass
class LabelledSet:
    """Images with boxes; ``classes`` in a fixed order, ``sources`` the provenance of
    each merged part (the ``info`` of a COCO file, or the folder read)."""

    classes: tuple[str, ...]
    images: list[ImageRecord]
    sources: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.images)

    def split(self, val_fraction: float) -> tuple[LabelledSet, LabelledSet]:
        """(train, validation): every k-th image goes to validation, deterministic."""
        if not 0 < val_fraction < 1:
            return self, LabelledSet(self.classes, [], self.sources)
        k = max(int(round(1 / val_fraction)), 2)
        val = [im for i, im in enumerate(self.images) if i % k == k - 1]
        train = [im for i, im in enumerate(self.images) if i % k != k - 1]
        return LabelledSet(self.classes, train, self.sources), LabelledSet(
            self.classes, val, self.sources
        )


#: How far (px) a box may reach past its image's edges: labelling tools round outwards.
EDGE_SLACK = 1.0


def check_size(path: str | Path, width: object, height: object, key: str) -> tuple[int, int]:
    """An image's (width, height): positive integers (a float such as 64.0 counts).

    Raises:
        DatasetError: naming the file, ``key`` and the values.
    """
    ok = all(
        isinstance(v, int | float)
        and not isinstance(v, bool)
        and math.isfinite(v)
        and v == int(v)
        and v > 0
        for v in (width, height)
    )
    if not ok:
        w, h = (f"{v:g}" if isinstance(v, float) else repr(v) for v in (width, height))
        raise DatasetError(path, f"image size {w} x {h}: expected positive integers (px)", key=key)
    return int(width), int(height)  # type: ignore[call-overload]  # checked numbers


def check_box(
    path: str | Path, box: tuple[float, float, float, float], size: tuple[int, int], key: str
) -> None:
    """Refuse a box (x0, y0, x1, y1) that is not finite, empty, or outside its image.

    NaN passes every comparison (a NaN box scored mAP 1.0), so finiteness comes first.

    Raises:
        DatasetError: naming the file, ``key`` and the box.
    """
    x0, y0, x1, y1 = box
    w, h = size
    shown = f"({x0:g}, {y0:g}, {x1:g}, {y1:g})"
    if not all(math.isfinite(v) for v in box):
        raise DatasetError(path, f"box {shown} is not finite", key=key)
    if x1 <= x0 or y1 <= y0:
        raise DatasetError(path, f"box {shown} is empty (size {x1 - x0:g} x {y1 - y0:g})", key=key)
    e = EDGE_SLACK
    if x0 < -e or y0 < -e or x1 > w + e or y1 > h + e:
        raise DatasetError(path, f"box {shown} lies outside its {w} x {h} image", key=key)


def load_dataset(path: str | Path) -> LabelledSet:
    """Read a dataset: a COCO JSON file, a folder holding one (``annotations.json``, or a
    single ``*.json``), or a folder of Pascal VOC XML files (LabelImg's output).

    Raises:
        DatasetError: nothing readable there, or a malformed file (named).
    """
    from picker.detection.coco import read_coco
    from picker.detection.voc import read_voc

    p = Path(path)
    if p.is_file() and p.suffix == ".json":
        return read_coco(p)
    if not p.is_dir():
        raise DatasetError(p, "no such dataset (a COCO .json file or a folder)")
    if (p / "annotations.json").is_file():
        return read_coco(p / "annotations.json")
    jsons = sorted(p.glob("*.json"))
    if len(jsons) == 1:
        return read_coco(jsons[0])
    if list(p.glob("*.xml")) or list(p.glob("Annotations/*.xml")):
        return read_voc(p)
    raise DatasetError(
        p, "no annotations.json, single COCO *.json or Pascal VOC *.xml files in this folder"
    )


def merge(sets: Sequence[LabelledSet]) -> LabelledSet:
    """One set from several: classes matched by name (union, in order of appearance)."""
    classes: list[str] = []
    images: list[ImageRecord] = []
    sources: list[dict[str, Any]] = []
    for s in sets:
        classes += [c for c in s.classes if c not in classes]
        images += s.images
        sources += s.sources
    return LabelledSet(tuple(classes), images, sources)


def load_datasets(paths: Sequence[str | Path]) -> LabelledSet:
    """:func:`load_dataset` on each path, merged."""
    return merge([load_dataset(p) for p in paths])


def check_classes(data: LabelledSet, model_classes: Sequence[str], where: str | Path) -> None:
    """Raise if the data uses a class the model does not have.

    Raises:
        DatasetError: naming the dataset, the missing classes and the model's classes.
    """
    used = {a.label for im in data.images for a in im.annotations}
    missing = sorted(used - set(model_classes))
    if missing:
        raise DatasetError(
            where,
            f"classes {missing} are not in the model's classes {list(model_classes)}",
            key="classes",
        )
