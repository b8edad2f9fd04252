"""Scene descriptions: what the simulated table holds, read from TOML (``sim/*.toml``).

A scene fixes the distributions; :func:`picker.sim.world.make_world` draws one world from it
with a seed. Lengths in metres, angles in degrees in the file (converted to radians here),
colours as RGB 0-255 in the file and BGR inside (OpenCV's order).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from picker.config import (
    Anything,
    Color,
    Int,
    Num,
    OneOf,
    Pair,
    Seq,
    Str,
    Table,
    Tables,
    config_error,
    load_toml,
)
from picker.paths import data_path
from picker.sim.glyphs import GLYPHS

BGR = tuple[int, int, int]

_MAX_BLOCKS = 100  # per world: more than a desktop table holds


@dataclass(frozen=True)
class BinSpec:
    name: str
    label: str  # the block class sorted into this bin
    center: tuple[float, float]  # m, world x y
    size: tuple[float, float]  # m
    color: BGR


@dataclass(frozen=True)
class LightingSpec:
    """Ranges sampled per frame (uniformly)."""

    intensity: tuple[float, float] = (0.8, 1.15)
    color_jitter: float = 0.06  # per-channel gain spread
    gradient: tuple[float, float] = (0.0, 0.3)  # brightness change across the image
    noise_sigma: tuple[float, float] = (1.0, 3.0)  # grey levels
    blur_sigma: tuple[float, float] = (0.0, 0.5)  # px


@dataclass(frozen=True)
class Scene:
    path: Path
    arm: str  # name of an arm description in hardware/ (arm4, arm5)
    table_size: tuple[float, float]
    table_color: BGR
    block_count: tuple[int, int]
    block_side: float
    fiducial_side: float
    fiducial_inset: float  # from the top face's edges to the fiducial's edges
    fiducial_color: BGR
    classes: tuple[str, ...]
    region_x: tuple[float, float]
    region_y: tuple[float, float]
    min_gap: float
    yaw_deg: tuple[float, float]  # block yaw relative to the radial direction from the base
    bins: tuple[BinSpec, ...]
    lighting: LightingSpec = field(default_factory=LightingSpec)


def _bgr(rgb: tuple[int, int, int]) -> BGR:
    return rgb[2], rgb[1], rgb[0]


_M = 5.0  # m: no scene length is larger; catches unit slips (mm for m) and huge numbers
_PAIR_M = Pair(Num(ge=-_M, le=_M))
_LIGHT = LightingSpec()

#: The scene file's declaration (lengths in m, angles in degrees, colours RGB 0-255).
SCENE_SCHEMA = Table(
    {
        "arm": Table({"description": Str(default="arm4")}, default={}),
        "table": Table(
            {
                "size": Pair(Num(gt=0, le=_M), ordered=False, default=(0.7, 0.7)),
                "color": Color(default=(222, 216, 205)),
            },
            default={},
        ),
        "blocks": Table(
            {
                "count": OneOf(
                    Int(ge=0, le=_MAX_BLOCKS), Pair(Int(ge=0, le=_MAX_BLOCKS)), default=(3, 5)
                ),
                "side": Num(gt=0, le=0.5, default=0.03),
                "classes": Seq(
                    Str(choices=tuple(sorted(GLYPHS))), min_len=1, unique=True, default=None
                ),
                "fiducial_side": Num(gt=0, le=0.5, default=0.006),
                "fiducial_inset": Num(ge=0, le=0.5, default=0.0015),
                "fiducial_color": Color(default=(200, 20, 25)),
                "region_x": Pair(_PAIR_M.item, default=(0.13, 0.27)),
                "region_y": Pair(_PAIR_M.item, default=(-0.07, 0.07)),
                "min_gap": Num(ge=0, le=_M, default=0.02),
                "yaw_deg": Pair(Num(ge=-180, le=180), default=(-15.0, 15.0)),
            }
        ),
        "bin": Tables(
            Table(
                {
                    "name": Str(default=None),
                    "label": Str(),
                    "center": Pair(_PAIR_M.item, ordered=False, names=("x", "y")),
                    "size": Pair(Num(gt=0, le=_M), ordered=False, default=(0.08, 0.08)),
                    "color": Color(),
                }
            ),
            default=(),
        ),
        "lighting": Table(
            {
                "intensity": Pair(Num(ge=0, le=10), default=_LIGHT.intensity),
                "color_jitter": Num(ge=0, le=1, default=_LIGHT.color_jitter),
                "gradient": Pair(Num(ge=0, le=1), default=_LIGHT.gradient),
                "noise_sigma": Pair(Num(ge=0, le=100), default=_LIGHT.noise_sigma),
                "blur_sigma": Pair(Num(ge=0, le=20), default=_LIGHT.blur_sigma),
            },
            default={},
        ),
        # Checked by picker.detection.config, which owns the detector's ranges.
        "detector": Anything(default=None),
    }
)


def load_scene(path: str | Path) -> Scene:
    """Load and validate a scene file.

    Raises:
        ConfigError: naming the file, the key and the problem.

    Example:
        >>> load_scene(default_scene_path()).block_side
        0.03
    """
    path = Path(path)
    doc = load_toml(path, SCENE_SCHEMA, "scene file")
    arm = doc["arm"]["description"]
    if not data_path("hardware", f"{arm}.toml").is_file():
        raise config_error(path, "arm.description", f"no arm description hardware/{arm}.toml")
    blocks = doc["blocks"]
    count = blocks["count"]
    if isinstance(count, int):
        count = (count, count)
    classes = blocks["classes"] or tuple(sorted(GLYPHS))
    side, fid, inset = blocks["side"], blocks["fiducial_side"], blocks["fiducial_inset"]
    if 2 * (fid + inset) >= side:
        raise config_error(
            path, "blocks", f"fiducials ({fid} m, inset {inset} m) do not fit on a {side} m face"
        )
    bins = []
    for i, b in enumerate(doc["bin"]):
        if b["label"] not in classes:
            raise config_error(
                path,
                f"bin[{i}].label",
                f"label {b['label']!r} is not one of the classes {classes}",
            )
        bins.append(
            BinSpec(
                name=b["name"] or b["label"],
                label=b["label"],
                center=b["center"],
                size=b["size"],
                color=_bgr(b["color"]),
            )
        )
    return Scene(
        path=path,
        arm=arm,
        table_size=doc["table"]["size"],
        table_color=_bgr(doc["table"]["color"]),
        block_count=count,
        block_side=side,
        fiducial_side=fid,
        fiducial_inset=inset,
        fiducial_color=_bgr(blocks["fiducial_color"]),
        classes=classes,
        region_x=blocks["region_x"],
        region_y=blocks["region_y"],
        min_gap=blocks["min_gap"],
        yaw_deg=blocks["yaw_deg"],
        bins=tuple(bins),
        lighting=LightingSpec(**doc["lighting"]),
    )


def default_scene_path() -> Path:
    return data_path("sim", "default.toml")


def sample_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi)) if lo_hi[1] > lo_hi[0] else float(lo_hi[0])
