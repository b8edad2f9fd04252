"""Photos of the blocks' top faces (a scene's ``[blocks.faces]``): class name -> image file.

A photo may have any size: its centred square is used (with a warning, once per file, when
it is not square), resized to the renderer's top-face texture. The renderer maps it over
the whole top face in place of the procedural glyph, under the same lighting, blur, noise
and viewpoint; the fiducial squares are drawn over it as on any block.
"""

from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from picker.config import brief, config_error
from picker.errors import ConfigError

__all__ = ["centre_square", "face_texture", "read_faces"]

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
_warned: set[str] = set()  # files warned about in this process: once per file


def _read(path: Path) -> np.ndarray | None:
    """The image as BGR uint8, or None when OpenCV cannot decode it."""
    try:
        data = np.fromfile(path, np.uint8)
    except OSError:
        return None
    if data.size == 0:
        return None
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


def centre_square(img: np.ndarray) -> np.ndarray:
    """The largest centred square of an image (a view, not a copy)."""
    h, w = img.shape[:2]
    s = min(h, w)
    y0, x0 = (h - s) // 2, (w - s) // 2
    return img[y0 : y0 + s, x0 : x0 + s]


def read_faces(scene_path: Path, faces: dict, classes: tuple[str, ...], warn: bool = True) -> dict:
    """Check a scene's ``[blocks.faces]`` table: class name -> the photo's resolved path.

    Paths are relative to the scene file. A photo that is not square gets a warning on
    stderr, once per file and process (``warn`` False: none, e.g. in render workers).

    Raises:
        ConfigError: a name that is not a class, a value that is no string, a file that is
            missing, or one that is no image OpenCV reads; naming ``blocks.faces.NAME``.
    """
    out: dict[str, Path] = {}
    for name, value in faces.items():
        key = f"blocks.faces.{name}"
        if name not in classes:
            raise config_error(
                scene_path, key, f"{name!r} is not one of the classes {list(classes)}"
            )
        if not isinstance(value, str) or not value:
            raise config_error(
                scene_path, key, f"expected an image file name (a string), got {brief(value)}"
            )
        path = Path(value).expanduser()
        path = path if path.is_absolute() else scene_path.parent / path
        if not path.is_file():
            what = "is a folder, not an image file" if path.is_dir() else "no such file"
            raise config_error(scene_path, key, f"{value!r}: {what} ({path})")
        img = _read(path)
        if img is None or img.size == 0:
            raise config_error(
                scene_path,
                key,
                f"{value!r}: not an image OpenCV can read ({path}; use one of "
                f"{', '.join(_IMAGE_SUFFIXES)})",
            )
        h, w = img.shape[:2]
        if h != w and warn and str(path) not in _warned:
            _warned.add(str(path))
            s = min(h, w)
            print(
                f"picker: warning: {scene_path}: {key}: {path} is {w} x {h} px, not square: "
                f"its centred {s} x {s} px square is used",
                file=sys.stderr,
            )
        out[name] = path
    return out


@lru_cache(maxsize=64)
def face_texture(path: str, size: int) -> np.ndarray:
    """The photo's centred square resized to ``size`` x ``size`` (BGR uint8, read-only;
    read once per process)."""
    img = _read(Path(path))
    if img is None:  # checked when the scene was read: the file changed since
        raise ConfigError(path, "the block face photo can no longer be read")
    sq = centre_square(img)
    interp = cv2.INTER_AREA if sq.shape[0] > size else cv2.INTER_CUBIC
    tex = cv2.resize(sq, (size, size), interpolation=interp)
    tex.setflags(write=False)
    return tex
