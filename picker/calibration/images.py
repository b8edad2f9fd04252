"""Folders of calibration images: listing them in natural order and reading them."""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from picker.errors import PickerError

__all__ = [
    "IMAGE_SUFFIXES",
    "ImageError",
    "common_size",
    "image_size",
    "list_images",
    "natural_key",
    "read_image",
    "read_images",
    "size_mismatch",
]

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


def image_size(image: np.ndarray) -> tuple[int, int]:
    """``(width, height)`` of an image array."""
    return image.shape[1], image.shape[0]


def size_mismatch(size: tuple[int, int], expected: tuple[int, int]) -> str:
    """The reason an image of another size is rejected."""
    return f"image size {size[0]}x{size[1]} differs from {expected[0]}x{expected[1]}"


def common_size(
    sizes: Sequence[tuple[int, int] | None], with_board: Sequence[tuple[int, int]]
) -> tuple[int, int] | None:
    """The size of most images with a board (``with_board``), ties broken by most images
    of all (``sizes``, None for unreadable ones), then by the first seen."""
    seen = [s for s in sizes if s is not None]
    order = list(dict.fromkeys(seen))
    if not order:
        return None
    return max(order, key=lambda s: (list(with_board).count(s), seen.count(s), -order.index(s)))


def read_images(paths: Iterable[Path]) -> Iterable[tuple[str, np.ndarray | str]]:
    """``(name, BGR image)`` for each path, or ``(name, why it is unreadable)``
    (see :func:`read_image`)."""
    for p in paths:
        image, why = read_image(p)
        yield p.name, image if image is not None else why


def read_image(path: Path) -> tuple[np.ndarray | None, str]:
    """A BGR image, or None and why it is unreadable.

    The decoders' own messages (libpng's "bad adaptive filter value", libjpeg's "Premature
    end of JPEG file", OpenCV's warnings) would go straight to the terminal ahead of the
    command's one-line answer; they are caught and returned as the reason instead.
    """
    with _native_stderr() as said:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    why = " ".join(line.strip() for line in said() if line.strip())
    if image is None:
        return None, f"unreadable ({why or 'not an image OpenCV can decode'})"
    return image, ""


@contextlib.contextmanager
def _native_stderr() -> Iterator[Callable[[], list[str]]]:
    """Send file descriptor 2 (what C libraries print to) to a temporary file meanwhile;
    yields a function that returns what was written, as lines."""
    lines: list[str] = []
    fd = 2  # the C libraries' stderr, whatever Python's sys.stderr is now
    if sys.stderr is not None:
        sys.stderr.flush()
    try:
        saved = os.dup(fd)
    except OSError:  # no descriptor 2 (a daemon): nothing will be printed anyway
        yield lambda: lines
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield lambda: lines
        finally:
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode("utf-8", "replace").splitlines())
