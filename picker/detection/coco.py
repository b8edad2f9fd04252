"""COCO detection JSON: read into a :class:`LabelledSet`, and write one.

COCO boxes are ``[x, y, w, h]`` with (x, y) the top-left pixel edge; here boxes are
(x0, y0, x1, y1) = (x, y, x + w, y + h). Category ids are matched to names; only the names
matter to the detector (the model's class order comes from its model card).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from picker.detection.data import Annotation, ImageRecord, LabelledSet, check_box, check_size
from picker.detection.errors import DatasetError
from picker.fileio import atomic_write_text


def _kind(kind: type | tuple) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "an object",
    }
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def _need(d: Any, key: str, kind: type | tuple, path: Path, where: str) -> Any:
    if not isinstance(d, dict):
        raise DatasetError(path, f"expected an object, got {d!r:.60}", key=where or None)
    if key not in d:
        raise DatasetError(path, "missing", key=f"{where}.{key}" if where else key)
    v = d[key]
    if not isinstance(v, kind) or isinstance(v, bool):
        raise DatasetError(
            path, f"expected {_kind(kind)}, got {v!r:.60}", key=f"{where}.{key}" if where else key
        )
    return v


def _read_doc(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(path, "no such COCO file") from None
    except UnicodeDecodeError as e:
        raise DatasetError(path, f"not UTF-8 text (byte {e.start}: {e.reason})") from None
    except json.JSONDecodeError as e:
        raise DatasetError(path, f"not valid JSON: {e}") from None
    if not isinstance(doc, dict):
        raise DatasetError(path, f"expected a JSON object, got {type(doc).__name__}")
    return doc


def _images(doc: dict[str, Any], path: Path) -> dict[int, ImageRecord]:
    images: dict[int, ImageRecord] = {}
    root = path.parent
    for i, im in enumerate(_need(doc, "images", list, path, "")):
        image_id = _need(im, "id", int, path, f"images[{i}]")
        where = f"images[{i}] (id {image_id})"
        if image_id in images:
            raise DatasetError(path, f"image id {image_id} given twice", key=f"{where}.id")
        name = _need(im, "file_name", str, path, where)
        p = root / name
        if not p.exists() and (root / "images" / name).exists():
            p = root / "images" / name
        if not p.is_file():  # found now, not at step 5000 of a training run
            raise DatasetError(
                path,
                f"image {name!r} not found in {root} or {root / 'images'}",
                key=f"{where}.file_name",
            )
        w, h = check_size(path, im.get("width"), im.get("height"), f"{where}.width/height")
        images[image_id] = ImageRecord(path=p, width=w, height=h)
    return images


def _add_annotation(
    a: Any, i: int, images: dict[int, ImageRecord], cats: dict[int, str], path: Path
) -> None:
    where = f"annotations[{i}]"
    if isinstance(a, dict) and "id" in a:
        where += f" (id {a['id']!r:.20})"
    image_id = _need(a, "image_id", int, path, where)
    cat = _need(a, "category_id", int, path, where)
    if image_id not in images:
        raise DatasetError(path, f"unknown image id {image_id}", key=f"{where}.image_id")
    if cat not in cats:
        raise DatasetError(path, f"unknown category id {cat}", key=f"{where}.category_id")
    bbox = _need(a, "bbox", list, path, where)
    if len(bbox) != 4 or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in bbox
    ):
        raise DatasetError(path, f"expected [x, y, w, h], got {bbox!r:.80}", key=f"{where}.bbox")
    x, y, w, h = (float(v) for v in bbox)
    crowd = a.get("iscrowd", 0)
    if crowd not in (0, 1) or isinstance(crowd, float):
        raise DatasetError(path, f"expected 0 or 1, got {crowd!r:.20}", key=f"{where}.iscrowd")
    rec = images[image_id]
    box = (x, y, x + w, y + h)
    check_box(path, box, (rec.width, rec.height), f"{where}.bbox (image id {image_id})")
    rec.annotations.append(Annotation(box, cats[cat], bool(crowd)))


def read_coco(path: str | Path) -> LabelledSet:
    """Read a COCO detection file; image paths resolve relative to the file's folder (or
    its ``images/`` subfolder).

    Raises:
        DatasetError: unreadable JSON, a missing field or one of the wrong type, an image
            file that is not there, an image size that is not positive, a repeated image
            id, an annotation of an unknown image or category, or a box that is not
            finite, empty or outside its image (the message names file, image or
            annotation, field and value).
    """
    path = Path(path)
    doc = _read_doc(path)
    cats: dict[int, str] = {}
    for i, c in enumerate(_need(doc, "categories", list, path, "")):
        cat_id = _need(c, "id", int, path, f"categories[{i}]")
        name = _need(c, "name", str, path, f"categories[{i}]").strip()
        if not name or cat_id in cats or name in cats.values():
            what = "an empty name" if not name else f"id {cat_id} or name {name!r} given twice"
            raise DatasetError(path, what, key=f"categories[{i}]")
        cats[cat_id] = name
    images = _images(doc, path)
    anns = _need(doc, "annotations", list, path, "") if "annotations" in doc else []
    for i, a in enumerate(anns):
        _add_annotation(a, i, images, cats, path)
    info = _need(doc, "info", dict, path, "") if "info" in doc else {}
    info = dict(info)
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
    # allow_nan=False: a NaN would be read back as a box that matches anything
    atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")
