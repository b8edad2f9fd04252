"""Scene descriptions: what the simulated table holds, read from TOML (``sim/*.toml``).

A scene fixes the distributions; :func:`picker.sim.world.make_world` draws one world from it
with a seed. Lengths in metres, angles in degrees in the file (converted to radians here),
colours as RGB 0-255 in the file and BGR inside (OpenCV's order).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from picker.errors import ConfigError
from picker.paths import data_path
from picker.sim.glyphs import GLYPHS
from picker.tomlfile import read_toml

BGR = tuple[int, int, int]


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


def _num(t: dict, key: str, path: Path, where: str, default=None) -> float:
    if key not in t:
        if default is None:
            raise ConfigError(path, "missing", key=f"{where}.{key}")
        return default
    v = t[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigError(path, f"expected a number, got {v!r}", key=f"{where}.{key}")
    return float(v)


def _pair(
    t: dict, key: str, path: Path, where: str, default=None, ordered=True
) -> tuple[float, float]:
    if key not in t:
        if default is None:
            raise ConfigError(path, "missing", key=f"{where}.{key}")
        return default
    v = t[key]
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int | float) for x in v)):
        raise ConfigError(path, f"expected [a, b], got {v!r}", key=f"{where}.{key}")
    if ordered and v[0] > v[1]:
        raise ConfigError(path, f"expected [min, max], got {v!r}", key=f"{where}.{key}")
    return float(v[0]), float(v[1])


def _color(t: dict, key: str, path: Path, where: str, default: BGR | None = None) -> BGR:
    if key not in t:
        if default is None:
            raise ConfigError(path, "missing", key=f"{where}.{key}")
        return default
    v = t[key]
    if not (
        isinstance(v, list) and len(v) == 3 and all(isinstance(x, int) and 0 <= x <= 255 for x in v)
    ):
        raise ConfigError(
            path, f"expected [r, g, b] with 0..255 integers, got {v!r}", key=f"{where}.{key}"
        )
    return int(v[2]), int(v[1]), int(v[0])


def load_scene(path: str | Path) -> Scene:
    """Load and validate a scene file.

    Raises:
        ConfigError: naming the file, the key and the problem.
    """
    path = Path(path)
    doc = read_toml(path, "scene file")
    table = doc.get("table", {})
    blocks = doc.get("blocks")
    if not isinstance(blocks, dict):
        raise ConfigError(path, "missing [blocks] table")
    arm = doc.get("arm", {}).get("description", "arm4")
    if not data_path("hardware", f"{arm}.toml").is_file():
        raise ConfigError(path, f"no arm description hardware/{arm}.toml", key="arm.description")
    count = blocks.get("count", [3, 5])
    if isinstance(count, int):
        count = [count, count]
    if not (
        isinstance(count, list)
        and len(count) == 2
        and all(isinstance(c, int) and c >= 0 for c in count)
    ):
        raise ConfigError(
            path, f"expected an integer or [min, max], got {count!r}", key="blocks.count"
        )
    classes = tuple(blocks.get("classes", sorted(GLYPHS)))
    unknown = [c for c in classes if c not in GLYPHS]
    if unknown or not classes:
        raise ConfigError(
            path, f"unknown classes {unknown}; known: {sorted(GLYPHS)}", key="blocks.classes"
        )
    side = _num(blocks, "side", path, "blocks", 0.03)
    fid = _num(blocks, "fiducial_side", path, "blocks", 0.006)
    inset = _num(blocks, "fiducial_inset", path, "blocks", 0.0015)
    if side <= 0 or fid <= 0 or inset < 0 or 2 * (fid + inset) >= side:
        raise ConfigError(
            path,
            f"fiducials ({fid} m, inset {inset} m) do not fit on a {side} m face",
            key="blocks",
        )
    bins = []
    for i, b in enumerate(doc.get("bin", [])):
        where = f"bin[{i}]"
        label = b.get("label")
        if label not in classes:
            raise ConfigError(
                path, f"label {label!r} is not one of the classes {classes}", key=f"{where}.label"
            )
        bins.append(
            BinSpec(
                name=str(b.get("name", label)),
                label=label,
                center=_pair(b, "center", path, where, ordered=False),
                size=_pair(b, "size", path, where, (0.08, 0.08)),
                color=_color(b, "color", path, where),
            )
        )
    lt = doc.get("lighting", {})
    lighting = LightingSpec(
        intensity=_pair(lt, "intensity", path, "lighting", LightingSpec.intensity),
        color_jitter=_num(lt, "color_jitter", path, "lighting", LightingSpec.color_jitter),
        gradient=_pair(lt, "gradient", path, "lighting", LightingSpec.gradient),
        noise_sigma=_pair(lt, "noise_sigma", path, "lighting", LightingSpec.noise_sigma),
        blur_sigma=_pair(lt, "blur_sigma", path, "lighting", LightingSpec.blur_sigma),
    )
    return Scene(
        path=path,
        arm=arm,
        table_size=_pair(table, "size", path, "table", (0.7, 0.7)),
        table_color=_color(table, "color", path, "table", (222, 216, 205)),
        block_count=(count[0], count[1]),
        block_side=side,
        fiducial_side=fid,
        fiducial_inset=inset,
        fiducial_color=_color(blocks, "fiducial_color", path, "blocks", (200, 20, 25)),
        classes=classes,
        region_x=_pair(blocks, "region_x", path, "blocks", (0.13, 0.27)),
        region_y=_pair(blocks, "region_y", path, "blocks", (-0.07, 0.07)),
        min_gap=_num(blocks, "min_gap", path, "blocks", 0.02),
        yaw_deg=_pair(blocks, "yaw_deg", path, "blocks", (-15.0, 15.0)),
        bins=tuple(bins),
        lighting=lighting,
    )


def default_scene_path() -> Path:
    return data_path("sim", "default.toml")


def sample_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi)) if lo_hi[1] > lo_hi[0] else float(lo_hi[0])
