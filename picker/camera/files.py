"""Camera files: OpenCV ``cv2.FileStorage`` YAML and ROS ``camera_info`` YAML.

:func:`load_camera` reads either (the format is detected from the content);
:func:`save_opencv_yaml` writes what OpenCV's calibration sample writes (``camera_matrix``,
``distortion_coefficients``, ``image_width``, ``image_height``, ``avg_reprojection_error``)
and :func:`save_ros_yaml` what ROS's camera_calibration_parsers write. Both write atomically
and can keep the previous file as ``<name>.bak``. 5 coefficients are ``plumb_bob``, 8 are
``rational_polynomial``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from picker.camera.checks import model_problem, shape_str
from picker.camera.model import CameraModel
from picker.config.yamlfile import StrictLoader, read_text
from picker.errors import ConfigError
from picker.fileio import atomic_write_text

__all__ = ["load_camera", "save_opencv_yaml", "save_ros_yaml", "sim_camera"]

#: The largest distortion coefficient accepted (magnitude).
_MAX_DISTORTION = 1e4

#: ROS distortion_model names by number of coefficients.
ROS_MODELS = {5: "plumb_bob", 8: "rational_polynomial"}


class _Loader(StrictLoader):
    """StrictLoader (``2e-3`` is a number, a repeated key an error) that understands
    OpenCV's ``!!opencv-matrix`` tags (as plain mappings)."""


def _construct_opencv(loader: yaml.SafeLoader, tag_suffix: str, node: yaml.Node) -> Any:
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)  # type: ignore[arg-type]  # a ScalarNode here


_Loader.add_multi_constructor("tag:yaml.org,2002:opencv-", _construct_opencv)

# OpenCV < 5 writes "%YAML:1.0", which is not a valid YAML directive.
_OPENCV_HEADER = re.compile(r"\A\s*%YAML:1\.0[^\n]*\n")


def _read_yaml(path: Path) -> tuple[dict[str, Any], Literal["opencv", "ros"]]:
    text = read_text(path, folder="is a directory, not a camera file")
    fmt: Literal["opencv", "ros"] = (
        "opencv" if _OPENCV_HEADER.match(text) or "!!opencv-matrix" in text else "ros"
    )
    text = _OPENCV_HEADER.sub("%YAML 1.1\n", text, count=1)
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(path, f"not valid YAML{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a YAML mapping of keys, got {type(data).__name__}")
    return data, fmt


def _matrix(path: Path, data: dict[str, Any], key: str) -> np.ndarray:
    """A ``{rows, cols, data}`` matrix (OpenCV or ROS) as a rows x cols float array."""
    if key not in data:
        raise ConfigError(path, "missing", key=key)
    node = data[key]
    if not isinstance(node, dict):
        raise ConfigError(path, f"must be a matrix with rows, cols and data, got {node!r}", key=key)
    for field in ("rows", "cols", "data"):
        if field not in node:
            raise ConfigError(path, f"matrix has no '{field}'", key=key)
    rows, cols, values = node["rows"], node["cols"], node["data"]
    for field, n in (("rows", rows), ("cols", cols)):
        if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
            raise ConfigError(path, f"'{field}' must be a positive integer, got {n!r}", key=key)
    if not isinstance(values, list):
        raise ConfigError(path, f"'data' must be a list of numbers, got {values!r}", key=key)
    if len(values) != rows * cols:
        raise ConfigError(
            path, f"'data' has {len(values)} values but rows x cols = {rows}x{cols}", key=key
        )
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(path, f"'data' value {i} is not a number: {v!r}", key=key)
    return np.array(values, dtype=np.float64).reshape(rows, cols)


def _int(path: Path, data: dict[str, Any], key: str) -> int:
    if key not in data:
        raise ConfigError(path, "missing", key=key)
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(path, f"must be an integer number of pixels, got {v!r}", key=key)
    if v <= 0:
        raise ConfigError(path, f"must be positive, got {v}", key=key)
    return v


def load_camera(path: str | Path, expect_size: tuple[int, int] | None = None) -> CameraModel:
    """Read a camera file, OpenCV ``cv2.FileStorage`` YAML or ROS ``camera_info`` YAML.

    The format is detected from the content (``%YAML:1.0`` header or ``!!opencv-matrix`` tags
    mean OpenCV). Distortion may have 4 coefficients (k3 = 0), 5 (plumb_bob) or 8 (rational).

    Args:
        path: the file.
        expect_size: ``(width, height)`` the caller needs; a file for another size is rejected.

    Raises:
        ConfigError: the file is missing, not YAML, lacks a key, or holds a wrong shape,
            non-finite value, non-positive focal length or image size, a principal point
            outside the image, or a size other than ``expect_size``.

    Example:
        >>> from picker.paths import data_path
        >>> load_camera(data_path("calibration", "sim_camera.yaml"), expect_size=(640, 480)).fx
        683.23
    """
    path = Path(path)
    data, fmt = _read_yaml(path)
    width = _int(path, data, "image_width")
    height = _int(path, data, "image_height")
    K = _matrix(path, data, "camera_matrix")
    if K.shape != (3, 3):
        raise ConfigError(path, f"must be 3x3, got {shape_str(K.shape)}", key="camera_matrix")
    if fmt == "ros" and "distortion_model" in data:
        model = data["distortion_model"]
        if model not in ROS_MODELS.values():
            raise ConfigError(
                path,
                f"unsupported distortion model {model!r} (plumb_bob: k1, k2, p1, p2, k3; "
                "rational_polynomial: k1, k2, p1, p2, k3, k4, k5, k6)",
                key="distortion_model",
            )
    if fmt == "ros":
        # Not used by the model, but a wrong shape means a damaged or mislabelled file.
        for key, shape in (("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))):
            if key in data and (m := _matrix(path, data, key)).shape != shape:
                want = shape_str(shape)
                raise ConfigError(path, f"must be {want}, got {shape_str(m.shape)}", key=key)
    D = _matrix(path, data, "distortion_coefficients")
    if min(D.shape) != 1 or D.size not in (4, 5, 8):
        raise ConfigError(
            path,
            "must be a vector of 4, 5 or 8 values (k1, k2, p1, p2[, k3[, k4, k5, k6]]), "
            f"got {shape_str(D.shape)}",
            key="distortion_coefficients",
        )
    if fmt == "ros" and data.get("distortion_model") == "rational_polynomial" and D.size != 8:
        raise ConfigError(
            path, f"rational_polynomial needs 8 values, got {D.size}", key="distortion_coefficients"
        )
    if np.isfinite(D).all() and np.abs(D).max() > _MAX_DISTORTION:
        # Past any lens; such values overflow the lens-fold computation later.
        raise ConfigError(
            path,
            f"coefficients beyond +-{_MAX_DISTORTION:g}: {D.ravel().tolist()}",
            key="distortion_coefficients",
        )
    dist = np.zeros(8 if D.size == 8 else 5)
    dist[: D.size] = D.ravel()
    problem = model_problem(K, dist, width, height)
    if problem is not None:
        raise ConfigError(path, problem[1], key=problem[0])
    if expect_size is not None and (width, height) != tuple(expect_size):
        raise ConfigError(
            path,
            f"image size {width}x{height} does not match the expected "
            f"{expect_size[0]}x{expect_size[1]}",
            key="image_width/image_height",
        )
    return CameraModel(K, dist, width, height)


def _num(v: float) -> str:
    # repr is the shortest string that reads back to the same float64: exact round trips.
    s = repr(float(v)) if v != 0 else "0.0"
    # PyYAML (YAML 1.1) reads "1e-05" as a string; it needs the mantissa's dot.
    if "e" in s and "." not in s:
        s = s.replace("e", ".0e")
    return s


def _comment_lines(comment: str | None) -> list[str]:
    return [f"# {line}".rstrip() for line in comment.splitlines()] if comment else []


def save_opencv_yaml(
    model: CameraModel,
    path: str | Path,
    comment: str | None = None,
    *,
    extra: dict[str, int | float | str] | None = None,
    backup: bool = False,
) -> Path | None:
    """Write ``model`` as OpenCV ``cv2.FileStorage`` YAML, atomically.

    Args:
        model: the camera.
        path: destination (``.yaml``).
        comment: optional text written as ``#`` lines under the header (e.g. provenance).
        extra: more scalar keys written after the matrices, e.g.
            ``{"avg_reprojection_error": 0.12}`` (as OpenCV's calibration sample writes).
        backup: keep the previous file as ``<path>.bak``.

    Returns:
        The backup's path when one was made.
    """

    def matrix(name: str, m: np.ndarray) -> list[str]:
        rows, cols = m.shape
        return [
            f"{name}: !!opencv-matrix",
            f"   rows: {rows}",
            f"   cols: {cols}",
            "   dt: d",
            f"   data: [ {', '.join(_num(v) for v in m.ravel())} ]",
        ]

    lines = [
        "%YAML:1.0",
        "---",
        *_comment_lines(comment),
        f"image_width: {model.width}",
        f"image_height: {model.height}",
        *matrix("camera_matrix", model.K),
        *matrix("distortion_coefficients", model.dist.reshape(-1, 1)),
        *_scalars(extra),
    ]
    return atomic_write_text(path, "\n".join(lines) + "\n", backup=backup)


def _scalars(extra: dict[str, int | float | str] | None) -> list[str]:
    out = []
    for key, v in (extra or {}).items():
        if isinstance(v, str):
            out.append(f"{key}: {json.dumps(v)}")
        elif isinstance(v, bool | int | np.integer):
            out.append(f"{key}: {int(v)}")
        else:
            out.append(f"{key}: {_num(v)}")
    return out


def save_ros_yaml(
    model: CameraModel,
    path: str | Path,
    camera_name: str = "camera",
    comment: str | None = None,
    *,
    backup: bool = False,
) -> Path | None:
    """Write ``model`` as a ROS ``camera_info`` YAML (as camera_calibration_parsers does).

    The rectification is identity and the projection ``[K | 0]`` (a monocular camera).

    Args:
        model: the camera.
        path: destination (``.yaml``).
        camera_name: the ``camera_name`` field.
        comment: optional text written as ``#`` lines at the top.
        backup: keep the previous file as ``<path>.bak``.

    Returns:
        The backup's path when one was made.
    """

    def matrix(name: str, m: np.ndarray) -> list[str]:
        rows, cols = m.shape
        return [
            f"{name}:",
            f"  rows: {rows}",
            f"  cols: {cols}",
            f"  data: [{', '.join(_num(v) for v in m.ravel())}]",
        ]

    P = np.hstack([model.K, np.zeros((3, 1))])
    name = (
        camera_name if re.fullmatch(r"[A-Za-z][\w/.-]*", camera_name) else json.dumps(camera_name)
    )
    lines = [
        *_comment_lines(comment),
        f"image_width: {model.width}",
        f"image_height: {model.height}",
        f"camera_name: {name}",
        *matrix("camera_matrix", model.K),
        f"distortion_model: {ROS_MODELS[model.dist.size]}",
        *matrix("distortion_coefficients", model.dist.reshape(1, -1)),
        *matrix("rectification_matrix", np.eye(3)),
        *matrix("projection_matrix", P),
    ]
    return atomic_write_text(path, "\n".join(lines) + "\n", backup=backup)


def sim_camera() -> CameraModel:
    """The simulated camera, ``calibration/sim_camera.yaml`` (seed 003 Table 3, 640x480)."""
    from picker.paths import sim_camera_path

    return load_camera(sim_camera_path(), expect_size=(640, 480))
