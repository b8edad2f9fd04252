"""Fiducial thresholds: :class:`FiducialConfig` and its loader, :func:`load_config`.

The file is ``calibration/fiducials.toml``; every key is required and each is checked
against its type and range on load, so a typo is an error naming the file and the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

from picker.config import Int, Num, Pair, Str, TableSchema, load_toml
from picker.errors import ConfigError
from picker.paths import data_path

__all__ = ["CONFIG_SCHEMA", "FiducialConfig", "load_config"]

_MAX_PX = 1e6  # no pixel quantity of a camera image is larger


@dataclass(frozen=True)
class FiducialConfig:
    """Thresholds for extraction, grouping and tracking (``calibration/fiducials.toml``).

    Each field's comment names its ``section.key`` in the file. Load with
    :func:`load_config`.
    """

    # [threshold]
    hue_low_max: int  # threshold.hue_low_max: red band 1 is hue [0, this]
    hue_high_min: int  # threshold.hue_high_min: red band 2 is hue [this, 179]
    sat_min: int  # threshold.sat_min
    val_min: int  # threshold.val_min
    # [morphology]
    open_px: int  # morphology.open_px: square kernel side, 1 = off
    close_px: int  # morphology.close_px
    # [blob]
    area_px: tuple[float, float]  # blob.area_px: [min, max] pixel count
    axis_ratio_min: float  # blob.axis_ratio_min: equivalent ellipse minor/major
    solidity_min: float  # blob.solidity_min
    centroid: Literal["weighted", "binary"]  # blob.centroid
    pad_px: int  # blob.pad_px: ring around the mask that the weighted centroid sees
    # [group]
    side_px: tuple[float, float]  # group.side_px: [min, max] adjacent-centre distance
    side_tolerance: float  # group.side_tolerance
    diagonal_tolerance: float  # group.diagonal_tolerance
    group_area_ratio_max: float  # group.area_ratio_max
    size_ratio: tuple[float, float]  # group.size_ratio: sqrt(area) / side
    # [track]
    max_jump_px: float  # track.max_jump_px
    track_area_ratio_max: float  # track.area_ratio_max

    def replace(self, **changes: Any) -> FiducialConfig:
        """A copy with some fields changed (for experiments and tests).

        Example:
            >>> cfg = load_config().replace(centroid="binary")
        """
        return dataclasses.replace(self, **changes)


def _ratio() -> Num:
    return Num(ge=0, le=1)


#: The file's declaration: every key required, ranges as the extraction needs them.
CONFIG_SCHEMA = TableSchema(
    {
        "threshold": TableSchema(
            {
                "hue_low_max": Int(ge=0, le=179),
                "hue_high_min": Int(ge=0, le=179),
                "sat_min": Int(ge=0, le=255),
                "val_min": Int(ge=0, le=255),
            }
        ),
        "morphology": TableSchema({"open_px": Int(ge=1, le=31), "close_px": Int(ge=1, le=31)}),
        "blob": TableSchema(
            {
                "area_px": Pair(Num(ge=1, le=_MAX_PX)),
                "axis_ratio_min": _ratio(),
                "solidity_min": _ratio(),
                "centroid": Str(choices=("weighted", "binary")),
                "pad_px": Int(ge=0, le=10),
            }
        ),
        "group": TableSchema(
            {
                "side_px": Pair(Num(ge=1, le=_MAX_PX)),
                "side_tolerance": _ratio(),
                "diagonal_tolerance": _ratio(),
                "area_ratio_max": Num(ge=1, le=_MAX_PX),
                "size_ratio": Pair(_ratio()),
            }
        ),
        "track": TableSchema(
            {"max_jump_px": Num(ge=0, le=_MAX_PX), "area_ratio_max": Num(ge=1, le=_MAX_PX)}
        ),
    }
)
# Two sections have an area_ratio_max; the dataclass tells them apart.
_FIELD = {("group", "area_ratio_max"): "group_area_ratio_max"}
_FIELD[("track", "area_ratio_max")] = "track_area_ratio_max"
assert {
    _FIELD.get((s, k), k)
    for s, t in CONFIG_SCHEMA.fields.items()
    for k in t.fields  # type: ignore[attr-defined]
} == {f.name for f in fields(FiducialConfig)}


def load_config(path: str | Path | None = None) -> FiducialConfig:
    """Load and validate a fiducial config file (default ``calibration/fiducials.toml``).

    Every key is required and unknown keys are errors, so a typo cannot silently fall back
    to a default.

    Raises:
        ConfigError: naming the file, the ``section.key`` and the problem.

    Example:
        >>> cfg = load_config()
        >>> cfg.hue_low_max < cfg.hue_high_min
        True
    """
    path = Path(path) if path is not None else data_path("calibration", "fiducials.toml")
    doc = load_toml(path, CONFIG_SCHEMA, "fiducial config file")
    values = {_FIELD.get((s, k), k): v for s, t in doc.items() for k, v in t.items()}
    cfg = FiducialConfig(**values)
    if cfg.hue_low_max >= cfg.hue_high_min:
        raise ConfigError(
            path,
            f"the red bands overlap: hue_low_max {cfg.hue_low_max} >= hue_high_min "
            f"{cfg.hue_high_min}",
            key="threshold.hue_high_min",
        )
    return cfg
