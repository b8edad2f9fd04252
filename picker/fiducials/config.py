"""Fiducial thresholds: :class:`FiducialConfig` and its loader, :func:`load_config`.

The file is ``calibration/fiducials.toml``; every key is required and each is checked
against its type and range on load, so a typo is an error naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

from picker.errors import ConfigError
from picker.paths import data_path
from picker.tomlfile import read_toml

__all__ = ["FiducialConfig", "load_config"]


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


# (section, key, field, kind, lo, hi): kind is int, float, pair, or a tuple of choices.
_SCHEMA: tuple[tuple[str, str, str, Any, float, float], ...] = (
    ("threshold", "hue_low_max", "hue_low_max", int, 0, 179),
    ("threshold", "hue_high_min", "hue_high_min", int, 0, 179),
    ("threshold", "sat_min", "sat_min", int, 0, 255),
    ("threshold", "val_min", "val_min", int, 0, 255),
    ("morphology", "open_px", "open_px", int, 1, 31),
    ("morphology", "close_px", "close_px", int, 1, 31),
    ("blob", "area_px", "area_px", "pair", 1, math.inf),
    ("blob", "axis_ratio_min", "axis_ratio_min", float, 0, 1),
    ("blob", "solidity_min", "solidity_min", float, 0, 1),
    ("blob", "centroid", "centroid", ("weighted", "binary"), 0, 0),
    ("blob", "pad_px", "pad_px", int, 0, 10),
    ("group", "side_px", "side_px", "pair", 1, math.inf),
    ("group", "side_tolerance", "side_tolerance", float, 0, 1),
    ("group", "diagonal_tolerance", "diagonal_tolerance", float, 0, 1),
    ("group", "area_ratio_max", "group_area_ratio_max", float, 1, math.inf),
    ("group", "size_ratio", "size_ratio", "pair", 0, 1),
    ("track", "max_jump_px", "max_jump_px", float, 0, math.inf),
    ("track", "area_ratio_max", "track_area_ratio_max", float, 1, math.inf),
)
assert {s[2] for s in _SCHEMA} == {f.name for f in fields(FiducialConfig)}


def _check_value(path: Path, key: str, v: Any, kind: Any, lo: float, hi: float) -> Any:
    if isinstance(kind, tuple):
        if v not in kind:
            raise ConfigError(path, f"expected one of {list(kind)}, got {v!r}", key=key)
        return v
    if kind == "pair":
        if not (
            isinstance(v, list)
            and len(v) == 2
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        ):
            raise ConfigError(path, f"expected [min, max], got {v!r}", key=key)
        a, b = float(v[0]), float(v[1])
        if not (lo <= a <= b <= hi):
            raise ConfigError(path, f"expected {lo:g} <= min <= max <= {hi:g}, got {v!r}", key=key)
        return a, b
    if isinstance(v, bool) or not isinstance(v, int | float) or (kind is int and v != int(v)):
        what = "an integer" if kind is int else "a number"
        raise ConfigError(path, f"expected {what}, got {v!r}", key=key)
    if not (lo <= v <= hi):
        raise ConfigError(path, f"must be in [{lo:g}, {hi:g}], got {v!r}", key=key)
    return int(v) if kind is int else float(v)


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
    doc = read_toml(path)
    known: dict[str, set[str]] = {}
    for section, key, *_ in _SCHEMA:
        known.setdefault(section, set()).add(key)
    for section, table in doc.items():
        if section not in known:
            raise ConfigError(path, f"unknown section; expected {sorted(known)}", key=section)
        if not isinstance(table, dict):
            raise ConfigError(path, f"expected a [{section}] table", key=section)
        for key in table:
            if key not in known[section]:
                raise ConfigError(
                    path, f"unknown key; expected {sorted(known[section])}", key=f"{section}.{key}"
                )
    values: dict[str, Any] = {}
    for section, key, name, kind, lo, hi in _SCHEMA:
        full = f"{section}.{key}"
        table = doc.get(section, {})
        if key not in table:
            raise ConfigError(path, "missing", key=full)
        values[name] = _check_value(path, full, table[key], kind, lo, hi)
    cfg = FiducialConfig(**values)
    if cfg.hue_low_max >= cfg.hue_high_min:
        raise ConfigError(
            path,
            f"the red bands overlap: hue_low_max {cfg.hue_low_max} >= hue_high_min "
            f"{cfg.hue_high_min}",
            key="threshold.hue_high_min",
        )
    return cfg
