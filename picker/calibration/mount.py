"""The calibrated camera mount: a file in ``calibration/`` the rig loads in place of the
URDF's nominal mount (the URDF stays the design value).

Format (YAML)::

    # picker camera mount (hand-eye calibration)
    parent: wrist_link            # the link the camera hangs from
    frame: camera
    translation_m: [0.05, 0.0, 0.035]
    rotation_thetau_rad: [-1.2092, 1.2092, -1.2092]
    method: park
    residual_deg: 0.02
    residual_mm: 0.3
    views: 20

Usage (an illustration, not run)::

        mount = load_mount("calibration/camera_mount.yaml")
        model = apply_mount(ArmModel(urdf), mount)  # model.fk(q, "camera") uses it
        model = calibrated_model(ArmModel(urdf))  # the default file if there is one
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from picker.calibration.hand_eye import pose_from_vector, pose_to_vector
from picker.config import Num, Seq, Str, TableSchema
from picker.config.yamlfile import read_yaml
from picker.errors import ConfigError
from picker.fileio import atomic_write_text
from picker.kinematics import ArmModel

__all__ = ["CameraMount", "apply_mount", "calibrated_model", "load_mount", "save_mount"]


@dataclass(frozen=True)
class CameraMount:
    """``T_parent_frame``: the camera frame's pose in its parent link [m]."""

    parent: str
    T_parent_frame: np.ndarray
    frame: str = "camera"
    info: dict | None = None


def save_mount(mount: CameraMount, path: str | Path, comment: str = "") -> Path | None:
    """Write atomically, keeping the previous file as ``.bak``; returns the backup's path."""
    v = pose_to_vector(mount.T_parent_frame)
    lines = [f"# {line}" for line in (comment or "picker camera mount").splitlines()]
    lines += [
        f"parent: {mount.parent}",
        f"frame: {mount.frame}",
        f"translation_m: [{', '.join(repr(float(x)) for x in v[:3])}]",
        f"rotation_thetau_rad: [{', '.join(repr(float(x)) for x in v[3:])}]",
    ]
    for k, val in (mount.info or {}).items():
        lines.append(f"{k}: {val!r}" if not isinstance(val, str) else f"{k}: {val}")
    return atomic_write_text(path, "\n".join(lines) + "\n", backup=True)


#: A mount file's keys; others (provenance: residuals, views) are kept as ``info``.
MOUNT_SCHEMA = TableSchema(
    {
        "parent": Str(),
        "frame": Str(default="camera"),
        # A camera on a desktop arm's wrist sits within a metre of its link.
        "translation_m": Seq(Num(ge=-1, le=1), length=3),
        "rotation_thetau_rad": Seq(Num(ge=-2 * math.pi, le=2 * math.pi), length=3),
    },
    open=True,
)


def load_mount(path: str | Path) -> CameraMount:
    """Read a mount file.

    Raises:
        ConfigError: missing file, not YAML, or a missing or malformed key.
    """
    path = Path(path)
    checked = MOUNT_SCHEMA.check(read_yaml(path), path)
    vals = [*checked["translation_m"], *checked["rotation_thetau_rad"]]
    info = {k: v for k, v in checked.items() if k not in MOUNT_SCHEMA.fields}
    return CameraMount(
        parent=checked["parent"],
        T_parent_frame=pose_from_vector(vals),
        frame=checked["frame"],
        info=info,
    )


def apply_mount(model: ArmModel, mount: CameraMount, source: str | Path | None = None) -> ArmModel:
    """The model with the calibrated mount in place of the URDF's.

    Args:
        source: the mount's file, which messages name (default: the URDF).

    Raises:
        ConfigError: the mount's frame is not a fixed frame on the arm's chain (key
            ``frame``), or its parent is not the link the frame hangs from in this URDF
            (key ``parent``).
    """
    where = source if source is not None else model.urdf
    arm = f"{model.urdf.name}"
    if not model.has_frame(mount.frame):
        raise ConfigError(where, f"{arm} has no frame {mount.frame!r} to mount", key="frame")
    try:
        actual = model.mount_parent(mount.frame)
    except ConfigError as e:
        raise ConfigError(where, f"{e.problem} (in {arm})", key="frame") from None
    if actual != mount.parent:
        raise ConfigError(
            where,
            f"camera mount is relative to {mount.parent!r} but {mount.frame!r} hangs from "
            f"{actual!r} in {arm}",
            key="parent",
        )
    return model.with_mount(mount.frame, mount.T_parent_frame)


#: Where ``picker calibrate hand-eye --out`` puts the mount for the rigs to find.
DEFAULT_MOUNT = ("calibration", "camera_mount.yaml")


def calibrated_model(model: ArmModel, path: str | Path | None = None) -> ArmModel:
    """The model a rig should use: with the calibrated camera mount when there is one.

    Args:
        model: the URDF's model (nominal mount).
        path: a mount file; default ``calibration/camera_mount.yaml`` if it exists.

    Returns:
        ``model`` with the mount applied, or ``model`` itself when no file is given or found.
    """
    if path is None:
        from picker.paths import data_path

        default = data_path(*DEFAULT_MOUNT)
        if not default.is_file():
            return model
        path = default
    return apply_mount(model, load_mount(path), path)
