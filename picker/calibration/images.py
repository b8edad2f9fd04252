"""Folders of calibration images: listing them in natural order and reading them."""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from picker.errors import PickerError

__all__ = ["IMAGE_SUFFIXES", "ImageError", "list_images", "natural_key", "read_images"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")


class ImageError(PickerError):
    """A folder of images is missing, empty, or its images cannot be used."""


def list_images(folder: str | Path) -> list[Path]:
    """The image files in a folder, sorted by name (natural order: img2 before img10).

    Raises:
        ImageError: not a folder, or no image files in it.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ImageError(f"{folder}: not a folder of images")
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    if not files:
        raise ImageError(f"{folder}: no images (looked for {', '.join(IMAGE_SUFFIXES)})")
    return sorted(files, key=natural_key)


def natural_key(p: Path) -> tuple:
    """Sort key that orders embedded numbers numerically (``img2`` < ``img10``)."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name))


def read_images(paths: Iterable[Path]) -> Iterable[tuple[str, np.ndarray | None]]:
    """``(name, BGR image or None when unreadable)`` for each path."""
    for p in paths:
        yield p.name, cv2.imread(str(p), cv2.IMREAD_COLOR)
