"""Images and labels as the network takes them: resized to the model's input size, RGB
float tensors in [0, 1] (3 x H x W), boxes scaled with the image."""

from __future__ import annotations

import os
import re
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch

from picker.detection.data import ImageRecord
from picker.detection.errors import DatasetError


def read_image(path: str | Path) -> np.ndarray:
    """BGR uint8 H x W x 3 of an image file.

    The decoders' own complaints (libpng's "Read Error", libjpeg's "Premature end of JPEG
    file", OpenCV's log lines) would print on stderr before, or without, any error of
    ours; they are caught and become the message instead. A file the decoder complains
    about is refused even where it returns pixels (a cut-off JPEG decodes half grey).

    Raises:
        DatasetError: the file is missing, empty, not an image, or damaged.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise DatasetError(p, "no such image file") from None
    except OSError as e:
        raise DatasetError(p, f"cannot read: {e.strerror or e}") from None
    if not data:
        raise DatasetError(p, "empty file (0 bytes), not an image")
    img, complaint = _decode_quietly(data)
    if img is None:
        raise DatasetError(
            p, "not an image OpenCV can decode" + (f": {complaint}" if complaint else "")
        )
    if complaint:
        raise DatasetError(p, f"damaged image: {complaint}")
    return img


def read_record(rec: ImageRecord) -> np.ndarray:
    """:func:`read_image` of a labelled image, refused where the file's size is not the
    size its labels were made for (boxes are in those pixels: a set labelled at 640x480
    whose files were stored at 320x240 would train on boxes twice too large).

    Raises:
        DatasetError: as :func:`read_image`, or the sizes differ.
    """
    img = read_image(rec.path)
    h, w = img.shape[:2]
    if (w, h) != (rec.width, rec.height):
        raise DatasetError(
            rec.path,
            f"the file is {w} x {h} px but its labels are for {rec.width} x {rec.height}",
        )
    return img


def _decode_quietly(data: bytes) -> tuple[np.ndarray | None, str]:
    """(decoded image or None, the decoders' last complaint on stderr, or "").

    The native libraries write to file descriptor 2 directly, so it is pointed at a
    temporary file while they run.
    """
    buf = np.frombuffer(data, np.uint8)
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        text = sink.read().decode("utf-8", "replace")
    lines = [_LOG_PREFIX.sub("", ln).strip() for ln in text.splitlines() if ln.strip()]
    return img, (lines[-1] if lines else "")


#: OpenCV's log prefix, e.g. "[ERROR:0@13.823] global grfmt_png.cpp:296 readHeader ".
_LOG_PREFIX = re.compile(r"^\[\w+:\d+@[\d.]+\]\s+global\s+\S+\s+\S+\s+")


def to_tensor(
    image_bgr: np.ndarray, input_size: tuple[int, int]
) -> tuple[torch.Tensor, float, float]:
    """Resize a BGR frame to ``input_size`` (w, h) and make the network's input.

    Returns:
        (3 x h x w float tensor RGB in [0, 1], sx, sy) where input px = frame px * (sx, sy).
    """
    h0, w0 = image_bgr.shape[:2]
    w, h = input_size
    if (w0, h0) != (w, h):
        interp = cv2.INTER_AREA if w < w0 else cv2.INTER_LINEAR
        image_bgr = cv2.resize(image_bgr, (w, h), interpolation=interp)
    rgb = np.ascontiguousarray(image_bgr[:, :, ::-1])
    t = torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0)
    return t, w / w0, h / h0


def record_tensors(
    rec: ImageRecord, classes: tuple[str, ...], input_size: tuple[int, int], flip: bool = False
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Network input and training target of one labelled image (``ignore`` boxes dropped).

    Target: ``boxes`` N x 4 float (input px), ``labels`` (N,) int64, 1-based into classes.
    """
    img = read_record(rec)
    t, sx, sy = to_tensor(img, input_size)
    index = {c: i + 1 for i, c in enumerate(classes)}
    boxes, labels = [], []
    for a in rec.annotations:
        if a.ignore:
            continue
        x0, y0, x1, y1 = a.box
        boxes.append([x0 * sx, y0 * sy, x1 * sx, y1 * sy])
        labels.append(index[a.label])
    b = torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4)
    if flip:
        t = t.flip(-1)
        w = float(input_size[0])
        b = torch.stack([w - b[:, 2], b[:, 1], w - b[:, 0], b[:, 3]], dim=1)
    return t, {"boxes": b, "labels": torch.tensor(labels, dtype=torch.int64)}
