"""Pascal VOC XML (what LabelImg writes): one ``.xml`` per image, in a folder.

Boxes in VOC are 1-based inclusive pixel indices (xmin..xmax); here they become pixel
edges: (xmin - 1, ymin - 1, xmax, ymax). ``difficult`` boxes are kept as ``ignore``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from picker.detection.data import Annotation, ImageRecord, LabelledSet, check_box, check_size
from picker.detection.errors import DatasetError

_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


def _text(node: ET.Element, tag: str, path: Path, where: str) -> str:
    child = node.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise DatasetError(path, "missing", key=f"{where}/{tag}")
    return child.text.strip()


def _number(node: ET.Element, tag: str, path: Path, where: str) -> float:
    s = _text(node, tag, path, where)
    try:
        v = float(s)
    except ValueError:
        raise DatasetError(path, f"expected a number, got {s!r}", key=f"{where}/{tag}") from None
    if not math.isfinite(v):  # "nan", "inf", "1e400"
        raise DatasetError(path, f"expected a finite number, got {s!r}", key=f"{where}/{tag}")
    return v


def _image_path(xml: Path, filename: str | None) -> Path:
    folders = (xml.parent, xml.parent.parent / "JPEGImages", xml.parent.parent / "images")
    if filename:
        for d in folders:
            if (d / filename).exists():
                return d / filename
    for d in folders:
        for s in _IMAGE_SUFFIXES:
            if (d / (xml.stem + s)).exists():
                return d / (xml.stem + s)
    raise DatasetError(xml, f"image {filename or xml.stem!r} not found beside it", key="filename")


def read_voc_file(xml: Path) -> ImageRecord:
    """One VOC annotation file.

    Raises:
        DatasetError: not XML, a missing field, a size that is not positive integers, or
            a box that is not finite, empty or outside the image.
    """
    try:
        root = ET.parse(xml).getroot()
    except ET.ParseError as e:
        raise DatasetError(xml, f"not valid XML: {e}") from None
    fn = root.find("filename")
    path = _image_path(xml, fn.text.strip() if fn is not None and fn.text else None)
    size = root.find("size")
    if size is None:
        raise DatasetError(xml, "missing", key="annotation/size")
    w, h = check_size(
        xml,
        _number(size, "width", xml, "size"),
        _number(size, "height", xml, "size"),
        "size/width,height",
    )
    rec = ImageRecord(path=path, width=w, height=h)
    for i, obj in enumerate(root.findall("object")):
        where = f"object[{i}]"
        name = _text(obj, "name", xml, where)
        bb = obj.find("bndbox")
        if bb is None:
            raise DatasetError(xml, "missing", key=f"{where}/bndbox")
        x0 = _number(bb, "xmin", xml, f"{where}/bndbox") - 1
        y0 = _number(bb, "ymin", xml, f"{where}/bndbox") - 1
        x1 = _number(bb, "xmax", xml, f"{where}/bndbox")
        y1 = _number(bb, "ymax", xml, f"{where}/bndbox")
        check_box(xml, (x0, y0, x1, y1), (w, h), f"{where} ({name})/bndbox")
        d = obj.find("difficult")
        difficult = d is not None and (d.text or "0").strip() == "1"
        rec.annotations.append(Annotation((x0, y0, x1, y1), name, difficult))
    return rec


def read_voc(folder: str | Path) -> LabelledSet:
    """Every ``*.xml`` in ``folder`` (or ``folder/Annotations``); classes sorted by name."""
    folder = Path(folder)
    files = sorted(folder.glob("*.xml")) or sorted((folder / "Annotations").glob("*.xml"))
    if not files:
        raise DatasetError(folder, "no Pascal VOC .xml files here")
    images = [read_voc_file(f) for f in files]
    classes = tuple(sorted({a.label for im in images for a in im.annotations}))
    return LabelledSet(classes, images, [{"path": str(folder), "format": "voc"}])
