"""The detector's randomisation ranges: the ``[detector]`` table of a scene file.

Every key is optional (the defaults below); a present key must have the right shape, and a
bad one raises :class:`picker.errors.ConfigError` naming the file and ``detector.KEY``.
Lengths in m, angles in degrees in the file, image sizes in px as (w, h).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from picker.errors import ConfigError
from picker.tomlfile import read_toml

Pair = tuple[float, float]


@dataclass(frozen=True)
class Randomisation:
    """Ranges the synthetic renderer samples from, uniformly unless said otherwise."""

    image_size: tuple[int, int] = (320, 240)
    block_count: tuple[int, int] = (0, 6)
    region_x: Pair = (0.11, 0.29)
    region_y: Pair = (-0.12, 0.12)
    yaw_deg: Pair = (-180.0, 180.0)
    approach_fraction: float = 0.5
    survey_jitter: float = 0.03
    tilt_deg: float = 8.0
    approach_height: Pair = (0.08, 0.22)
    approach_offset: float = 0.5
    intensity: Pair = (0.55, 1.4)
    color_cast: float = 0.15
    gradient: Pair = (0.0, 0.5)
    noise_sigma: Pair = (0.5, 6.0)
    blur_sigma: Pair = (0.0, 1.4)
    motion_blur_px: Pair = (0.0, 5.0)
    jpeg_quality: tuple[int, int] = (35, 95)
    greyscale_p: float = 0.1
    saturation: Pair = (0.5, 1.4)
    distractors: tuple[int, int] = (0, 6)
    red_distractor_p: float = 0.4
    occluder_p: float = 0.25
    table_texture_p: float = 0.7
    #: labelling: a block is ``ignore`` below this share of its outline in view, unoccluded
    min_visible: float = 0.6
    #: ... or below this share of its glyph's square (a block seen by its sides or by one
    #: corner of its top can be found but not named)
    min_glyph_visible: float = 0.5

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready copy (for the dataset's provenance)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


_PROBABILITIES = {"approach_fraction", "greyscale_p", "red_distractor_p", "occluder_p"}
_PROBABILITIES |= {"table_texture_p", "min_visible", "min_glyph_visible"}
_INTEGER_PAIRS = {"image_size", "block_count", "jpeg_quality", "distractors"}


def _check(path: Path, key: str, value: Any, default: Any) -> Any:
    where = f"detector.{key}"
    if isinstance(default, tuple):
        kind = int if key in _INTEGER_PAIRS else (int, float)
        ok = (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, kind) and not isinstance(v, bool) for v in value)
        )
        if not ok:
            what = "integers" if kind is int else "numbers"
            raise ConfigError(path, f"expected [a, b] with {what}, got {value!r}", key=where)
        if not all(math.isfinite(v) for v in value):  # NaN passes every comparison below
            raise ConfigError(path, f"expected finite numbers, got {value!r}", key=where)
        if key != "image_size" and value[0] > value[1]:
            raise ConfigError(path, f"expected [min, max], got {value!r}", key=where)
        if key in _INTEGER_PAIRS and value[0] < (1 if key == "image_size" else 0):
            raise ConfigError(path, f"expected non-negative values, got {value!r}", key=where)
        return tuple(int(v) for v in value) if kind is int else tuple(float(v) for v in value)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(path, f"expected a finite number, got {value!r}", key=where)
    if key in _PROBABILITIES and not 0.0 <= value <= 1.0:
        raise ConfigError(path, f"expected a probability in [0, 1], got {value!r}", key=where)
    if value < 0:
        raise ConfigError(path, f"expected a non-negative number, got {value!r}", key=where)
    return float(value)


def load_randomisation(path: str | Path) -> Randomisation:
    """Read the ``[detector]`` table of a scene file (defaults where it is absent).

    Raises:
        ConfigError: an unknown key, or a value of the wrong shape or range.
    """
    path = Path(path)
    table = read_toml(path, "scene file").get("detector", {})
    if not isinstance(table, dict):
        raise ConfigError(path, "expected a [detector] table", key="detector")
    defaults = Randomisation()
    known = {f.name for f in fields(Randomisation)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(path, f"unknown keys {unknown}; known: {sorted(known)}", key="detector")
    values = {k: _check(path, k, v, getattr(defaults, k)) for k, v in table.items()}
    if values.get("jpeg_quality", (35, 95))[1] > 100:
        raise ConfigError(path, "JPEG quality is at most 100", key="detector.jpeg_quality")
    return Randomisation(**values)
