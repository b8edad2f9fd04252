"""COCO detection JSON: read into a :class:`LabelledSet`, and write one.

COCO boxes are ``[x, y, w, h]`` with (x, y) the top-left pixel edge; here boxes are
(x0, y0, x1, y1) = (x, y, x + w, y + h). Category ids are matched to names; only the names
matter to the detector (the model's class order comes from its model card).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from picker.detection.data import Annotation, ImageRecord, LabelledSet
from picker.detection.errors import DatasetError
from picker.fileio import atomic_write_text


def _need(d: Any, key: str, kind: type | tuple, path: Path, where: str) -> Any:
    if not isinstance(d, dict) or key not in d:
        raise DatasetError(path, "missing", key=f"{where}.{key}")
    v = d[key]
    if not isinstance(v, kind) or isinstance(v, bool):
        raise DatasetError(path, f"expected {kind}, got {v!r}", key=f"{where}.{key}")
    return v


def read_coco(path: str | Path) -> LabelledSet:
    """Read a COCO detection file; image paths resolve relative to the file's folder (or
    its ``images/`` subfolder).

    Raises:
        DatasetError: unreadable JSON, a missing field, an annotation of an unknown image
            or category, or a box of non-positive size (the message names file and field).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(path, "no such COCO file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(path, f"not valid JSON: {e}") from None
    cats = {}
    for i, c in enumerate(_need(doc, "categories", list, path, "")):
        cats[_need(c, "id", int, path, f"categories[{i}]")] = str(
            _need(c, "name", str, path, f"categories[{i}]")
        )
    images: dict[int, ImageRecord] = {}
    root = path.parent
    for i, im in enumerate(_need(doc, "images", list, path, "")):
        where = f"images[{i}]"
        name = _need(im, "file_name", str, path, where)
        p = root / name
        if not p.exists() and (root / "images" / name).exists():
            p = root / "images" / name
        images[_need(im, "id", int, path, where)] = ImageRecord(
            path=p,
            width=int(_need(im, "width", int, path, where)),
            height=int(_need(im, "height", int, path, where)),
        )
    for i, a in enumerate(doc.get("annotations", [])):
        where = f"annotations[{i}]"
        image_id = _need(a, "image_id", int, path, where)
        cat = _need(a, "category_id", int, path, where)
        if image_id not in images:
            raise DatasetError(path, f"unknown image id {image_id}", key=f"{where}.image_id")
        if cat not in cats:
            raise DatasetError(path, f"unknown category id {cat}", key=f"{where}.category_id")
        bbox = _need(a, "bbox", list, path, where)
        if len(bbox) != 4 or not all(isinstance(v, int | float) for v in bbox):
            raise DatasetError(path, f"expected [x, y, w, h], got {bbox!r}", key=f"{where}.bbox")
        x, y, w, h = (float(v) for v in bbox)
        if w <= 0 or h <= 0:
            raise DatasetError(path, f"box of size {w} x {h}", key=f"{where}.bbox")
        images[image_id].annotations.append(
            Annotation((x, y, x + w, y + h), cats[cat], bool(a.get("iscrowd", 0)))
        )
    info = dict(doc.get("info", {}))
    info.setdefault("path", str(path))
    return LabelledSet(tuple(cats[k] for k in sorted(cats)), list(images.values()), [info])


def coco_dict(data: LabelledSet, root: Path, info: dict[str, Any] | None = None) -> dict:
    """The COCO document of a set; file names relative to ``root``; ids from 1."""
    cat_id = {c: i + 1 for i, c in enumerate(data.classes)}
    images: list[dict] = []
    anns: list[dict] = []
    for i, im in enumerate(data.images, start=1):
        try:
            name = str(Path(im.path).resolve().relative_to(root.resolve()))
        except ValueError:  # outside the folder (a merged set): absolute
            name = str(Path(im.path).resolve())
        images.append({"id": i, "file_name": name, "width": im.width, "height": im.height})
        for a in im.annotations:
            x0, y0, x1, y1 = a.box
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i,
                    "category_id": cat_id[a.label],
                    "bbox": [round(x0, 2), round(y0, 2), round(x1 - x0, 2), round(y1 - y0, 2)],
                    "area": round((x1 - x0) * (y1 - y0), 2),
                    "iscrowd": int(a.ignore),
                }
            )
    return {
        "info": info or {},
        "images": images,
        "annotations": anns,
        "categories": [{"id": cat_id[c], "name": c} for c in data.classes],
    }


def write_coco(path: str | Path, data: LabelledSet, info: dict[str, Any] | None = None) -> None:
    """Write ``data`` as a COCO file (atomically), image names relative to its folder."""
    path = Path(path)
    doc = coco_dict(data, path.parent, info)
    atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
