"""Scene descriptions: what the simulated table holds, read from TOML (``sim/*.toml``).

A scene fixes the distributions; :func:`picker.sim.world.make_world` draws one world from it
with a seed. Lengths in metres, angles in degrees in the file (converted to radians here),
colours as RGB 0-255 in the file and BGR inside (OpenCV's order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from picker.config import (
    Anything,
    Bool,
    Color,
    Int,
    Num,
    OneOf,
    Pair,
    Seq,
    Str,
    Tables,
    TableSchema,
    config_error,
    did_you_mean,
    load_toml,
)
from picker.paths import data_path, default_scene_path  # noqa: F401 (re-exported)
from picker.sim.faces import read_faces
from picker.sim.glyphs import glyph_names
from picker.sim.table_motion import MOTION_SCHEMA, TableMotion, check_motion, parse_motion

BGR = tuple[int, int, int]

_MAX_BLOCKS = 100  # per world: more than a desktop table holds


@dataclass(frozen=True)
class BinSpec:
    name: str
    label: str  # the block class sorted into this bin
    center: tuple[float, float]  # m, world x y
    size: tuple[float, float]  # m
    color: BGR
    capacity: int | None = None  # blocks it holds; None: as many slots as its floor has


@dataclass(frozen=True)
class LightingSpec:
    """Ranges sampled per frame (uniformly)."""

    intensity: tuple[float, float] = (0.8, 1.15)
    color_jitter: float = 0.06  # per-channel gain spread
    gradient: tuple[float, float] = (0.0, 0.3)  # brightness change across the image
    noise_sigma: tuple[float, float] = (1.0, 3.0)  # grey levels
    blur_sigma: tuple[float, float] = (0.0, 0.5)  # px


@dataclass(frozen=True)
class SurveySpec:
    """How the task surveys the table: its fixed waist turns (``cover`` false), or views
    generated to cover the whole block region (``cover`` true; see picker.task.survey)."""

    cover: bool = False
    height: float = 0.25  # camera above the table [m]
    overlap: float = 0.25  # share of a view's footprint shared with its neighbours
    # Surveys of the table after the planned blocks run out, while blocks were placed since
    # the last one: on a crowded table a block hidden among its neighbours (the detector
    # misses touching blocks) shows once they are gone.
    again: int = 0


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
    #: block centres also within these distances [m] and bearings [rad] from the base
    region_r: tuple[float, float] | None = None
    region_bearing: tuple[float, float] | None = None
    packing: str = "circles"  # min_gap between circumscribed circles, or between "squares"
    survey: SurveySpec = field(default_factory=lambda: SurveySpec())
    #: (class, photo file) for the classes painted from a photo (``[blocks.faces]``)
    faces: tuple[tuple[str, str], ...] = ()
    #: a turntable or belt carrying the blocks (``[motion]``; picker.sim.table_motion)
    motion: TableMotion | None = None

    def face_of(self, label: str) -> str | None:
        """The photo file of a class's top face, or None: its procedural glyph."""
        return next((f for c, f in self.faces if c == label), None)


def _bgr(rgb: tuple[int, int, int]) -> BGR:
    return rgb[2], rgb[1], rgb[0]


_M = 5.0  # m: no scene length is larger; catches unit slips (mm for m) and huge numbers
_PAIR_M = Pair(Num(ge=-_M, le=_M))
_LIGHT = LightingSpec()

#: The scene file's declaration (lengths in m, angles in degrees, colours RGB 0-255).
SCENE_SCHEMA = TableSchema(
    {
        "arm": TableSchema({"description": Str(default="arm4")}, default={}),
        "table": TableSchema(
            {
                "size": Pair(Num(gt=0, le=_M), ordered=False, default=(0.7, 0.7)),
                "color": Color(default=(222, 216, 205)),
            },
            default={},
        ),
        "blocks": TableSchema(
            {
                "count": OneOf(
                    Int(ge=0, le=_MAX_BLOCKS), Pair(Int(ge=0, le=_MAX_BLOCKS)), default=(3, 5)
                ),
                "side": Num(gt=0, le=0.5, default=0.03),
                # Checked in load_scene: each class has a photo or a procedural glyph.
                "classes": Seq(Str(), min_len=1, unique=True, default=None),
                "faces": TableSchema({}, open=True, default={}),
                "fiducial_side": Num(gt=0, le=0.5, default=0.006),
                "fiducial_inset": Num(ge=0, le=0.5, default=0.0015),
                "fiducial_color": Color(default=(200, 20, 25)),
                "region_x": Pair(_PAIR_M.item, default=(0.13, 0.27)),
                "region_y": Pair(_PAIR_M.item, default=(-0.07, 0.07)),
                "min_gap": Num(ge=0, le=_M, default=0.02),
                "yaw_deg": Pair(Num(ge=-180, le=180), default=(-15.0, 15.0)),
                "region_r": Pair(Num(ge=0, le=_M), default=None),
                "region_bearing_deg": Pair(Num(ge=-180, le=180), default=None),
                "packing": Str(choices=("circles", "squares"), default="circles"),
            }
        ),
        "bin": Tables(
            TableSchema(
                {
                    "name": Str(default=None),
                    "label": Str(),
                    "center": Pair(_PAIR_M.item, ordered=False, names=("x", "y")),
                    "size": Pair(Num(gt=0, le=_M), ordered=False, default=(0.08, 0.08)),
                    "color": Color(),
                    "capacity": Int(ge=1, le=1000, default=None),
                }
            ),
            default=(),
        ),
        "survey": TableSchema(
            {
                "cover": Bool(default=False),
                "height": Num(gt=0, le=1, default=0.25),
                "overlap": Num(ge=0, lt=1, default=0.25),
                "again": Int(ge=0, le=5, default=0),
            },
            default={},
        ),
        "lighting": TableSchema(
            {
                "intensity": Pair(Num(ge=0, le=10), default=_LIGHT.intensity),
                "color_jitter": Num(ge=0, le=1, default=_LIGHT.color_jitter),
                "gradient": Pair(Num(ge=0, le=1), default=_LIGHT.gradient),
                "noise_sigma": Pair(Num(ge=0, le=100), default=_LIGHT.noise_sigma),
                "blur_sigma": Pair(Num(ge=0, le=20), default=_LIGHT.blur_sigma),
            },
            default={},
        ),
        "motion": MOTION_SCHEMA,
        # Checked by picker.detection.config, which owns the detector's ranges.
        "detector": Anything(default=None),
    }
)


def load_scene(path: str | Path, *, warn: bool = True) -> Scene:
    """Load and validate a scene file.

    The classes are ``blocks.classes``; without it, the classes of ``[blocks.faces]`` (in
    the file's order), or else every procedural glyph of ``sim/glyphs.toml`` (sorted).
    ``warn`` False: no warning on stderr (a photo that is not square), for render workers.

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
    classes = blocks["classes"] or tuple(blocks["faces"]) or glyph_names()
    faces = read_faces(path, blocks["faces"], classes, warn=warn)
    _check_glyphs(path, classes, faces)
    side, fid, inset = blocks["side"], blocks["fiducial_side"], blocks["fiducial_inset"]
    if 2 * (fid + inset) >= side:
        raise config_error(
            path, "blocks", f"fiducials ({fid} m, inset {inset} m) do not fit on a {side} m face"
        )
    bearing = blocks["region_bearing_deg"]
    scene = Scene(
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
        bins=_bins(path, doc["bin"], classes, side),
        lighting=LightingSpec(**doc["lighting"]),
        region_r=blocks["region_r"],
        region_bearing=None
        if bearing is None
        else (math.radians(bearing[0]), math.radians(bearing[1])),
        packing=blocks["packing"],
        survey=SurveySpec(**doc["survey"]),
        faces=tuple((c, str(faces[c])) for c in classes if c in faces),
        motion=parse_motion(path, doc["motion"]),
    )
    check_layout(scene)
    if scene.motion is not None:
        reach = reach_radius(scene.arm, scene.block_side / 2)
        motion = check_motion(
            path, scene.motion, region_corners(scene), scene.table_size, scene.bins, reach
        )
        scene = replace(scene, motion=motion)
    return scene


def _check_glyphs(path: Path, classes: tuple[str, ...], faces: dict[str, Path]) -> None:
    """Every class without a photo names a procedural glyph."""
    glyphs = glyph_names()
    for c in classes:
        if c not in faces and c not in glyphs:
            raise config_error(
                path,
                "blocks.classes",
                f"expected a class with a photo in [blocks.faces] or one of the procedural "
                f"glyphs {list(glyphs)}, got {c!r}{did_you_mean(c, glyphs)}",
            )


def _bins(
    path: Path, docs: list[dict], classes: tuple[str, ...], side: float
) -> tuple[BinSpec, ...]:
    """The bins, each labelled with a class of the scene; one name each; a ``capacity`` no
    more than its floor holds side by side (the task plans fewer slots if blocks turn)."""
    bins: list[BinSpec] = []
    for i, b in enumerate(docs):
        most = math.floor(b["size"][0] / side) * math.floor(b["size"][1] / side)
        if b["capacity"] is not None and b["capacity"] > most:
            raise config_error(
                path,
                f"bin[{i}].capacity",
                f"{b['capacity']} blocks of {side} m do not fit a {b['size'][0]} x "
                f"{b['size'][1]} m bin side by side (at most {most})",
            )
        if b["label"] not in classes:
            raise config_error(
                path,
                f"bin[{i}].label",
                f"label {b['label']!r} is not one of the classes {classes}",
            )
        name = b["name"] or b["label"]
        if any(o.name == name for o in bins):
            raise config_error(path, f"bin[{i}].name", f"two bins are named {name!r}")
        bins.append(
            BinSpec(name, b["label"], b["center"], b["size"], _bgr(b["color"]), b["capacity"])
        )
    unsorted = [c for c in classes if not any(b.label == c for b in bins)]
    if bins and unsorted:  # a scene without bins is a picture, not a task
        raise config_error(
            path,
            "bin",
            f"no bin for the class(es) {', '.join(unsorted)}: their blocks would have "
            "nowhere to go",
        )
    return tuple(bins)


def check_layout(scene: Scene) -> None:
    """Every block and bin lies on the table, and every block within the arm's reach.

    Raises:
        ConfigError: naming the block region's corner (or the bin) and its position.
    """
    half = np.array(scene.table_size) / 2
    r = scene.block_side / 2
    w, h = scene.table_size
    for xy in region_corners(scene):
        if np.any(np.abs(xy) > half - r):
            raise config_error(
                scene.path,
                "blocks.region_x/region_y",
                f"a block at ({xy[0]:.3f}, {xy[1]:.3f}) m would lie off the {w} x {h} m table "
                f"(centred on the arm's base)",
            )
    for i, b in enumerate(scene.bins):
        if np.any(np.abs(np.array(b.center)) + np.array(b.size) / 2 > half):
            raise config_error(
                scene.path,
                f"bin[{i}].center",
                f"bin {b.name!r} at ({b.center[0]:.3f}, {b.center[1]:.3f}) m does not lie on "
                f"the {w} x {h} m table",
            )
    reach = reach_radius(scene.arm, scene.block_side / 2)
    far = max(region_corners(scene), key=lambda xy: float(np.hypot(*xy)))
    if scene.region_r is None and np.hypot(*far) > reach:
        raise config_error(
            scene.path,
            "blocks.region_x/region_y",
            f"a block at ({far[0]:.3f}, {far[1]:.3f}) m, {np.hypot(*far):.3f} m from the base, "
            f"is beyond the reach of {scene.arm} ({reach:.3f} m at most)",
        )
    if scene.region_r is not None and scene.region_r[1] > reach:
        raise config_error(
            scene.path,
            "blocks.region_r",
            f"blocks up to {scene.region_r[1]} m from the base are beyond the reach of "
            f"{scene.arm} ({reach:.3f} m at most)",
        )


def region_corners(scene: Scene) -> np.ndarray:
    """The four corners of the block region's box (x, y) [m], 4 x 2."""
    (x0, x1), (y0, y1) = scene.region_x, scene.region_y
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def reach_radius(arm: str, z: float) -> float:
    """An upper bound [m] on how far from the waist axis the tool reaches, pointing down, at
    height ``z`` above the table: the links from the shoulder to the wrist pitch, stretched,
    with the wrist-to-tool segment vertical (arm4, arm5: the tool is on the wrist's axis).
    """
    from picker.dynamixel.servo_map import load_servo_map
    from picker.kinematics import ArmModel

    servo_map = load_servo_map(data_path("hardware", f"{arm}.toml"))
    model = ArmModel(servo_map.urdf, servo_map.joint_names)
    q0 = np.zeros(model.nq)
    joints = [T[:3, 3] for T in model.joint_poses(q0).values()]
    tool = model.fk(q0, "tool")[:3, 3]
    pitch = model.nq - 1 - int(model.has_wrist_roll)  # the last joint that is not a roll
    chain = joints[1 : pitch + 1]
    links = sum(float(np.linalg.norm(b - a)) for a, b in zip(chain, chain[1:], strict=False))
    z_wrist = z + float(np.linalg.norm(tool - joints[pitch]))
    offset = float(np.hypot(*joints[1][:2]))
    return offset + math.sqrt(max(0.0, links**2 - (z_wrist - joints[1][2]) ** 2))


def sample_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi)) if lo_hi[1] > lo_hi[0] else float(lo_hi[0])


def at_speed(scene: Scene, speed: float | None) -> Scene:
    """The scene with its table moving at ``speed`` [m/s] (0: still; None: as it is), for
    ``picker bench pick --moving``.

    Raises:
        ConfigError: the scene has no ``[motion]`` to set the speed of, or the speed is
            negative or over 0.5 m/s.
    """
    if speed is None:
        return scene
    if scene.motion is None:
        raise config_error(scene.path, "motion", "--moving needs a scene with a [motion] table")
    if not 0 <= speed <= 0.5:
        raise config_error(scene.path, "motion.speed", f"--moving {speed}: expected 0-0.5 m/s")
    return replace(scene, motion=replace(scene.motion, speed=speed) if speed > 0 else None)
