"""The rig file (``rigs/NAME/rig.toml``): every file and setting one rig needs, in one place.

A rig file names the backend, the arm description (URDF) and its servo map, the port and
baud, the camera (device, image size), its intrinsics and mount, the detector, the scene
(its bins) and, for a simulated rig, the truth the simulated hardware is built to. Every
path is relative to the rig file's folder, so a rig folder can be moved or shipped whole::

    backend = "hil"                        # sim | hil | real

    [arm]
    servo_map = "../../hardware/arm4.toml" # required
    urdf = "../../hardware/arm4.urdf"      # default: the URDF the servo map names
    port = "/dev/ttyUSB0"                  # real only; default: the servo map's
    baud = 1000000                         # checked against every servo of the map

    [camera]
    device = 0                             # real only: index, video file or frame folder
    size = [640, 480]                      # [width, height] px, checked against intrinsics
    intrinsics = "cam.yaml"                # required for real; sim/HIL: the controller's
    mount = "camera_mount.yaml"            # hand-eye mount; default: the URDF's

    [task]
    scene = "../../sim/default.toml"       # blocks and bins (default: sim/default.toml)
    detector = "../../models/blocks"       # a model folder, or "truth" (sim/HIL only)

    [sim]
    truth = "../../sim/truths/worn_arm.toml"   # or "random" (drawn from --seed)
    drawing = "../../hardware/arm4.toml"       # the truth's servo map, when servo_map is
                                               # a calibrated one (default: servo_map)

:func:`load_rig_spec` checks the file itself (keys, types, that each named file exists,
which entries go with which backend); :func:`picker.rigs.checks.check_rig` then reads the
named files and checks them against each other, and :func:`picker.rigs.open.open_rig`
builds the rig.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from picker.config import Int, OneOf, Pair, Str, TableSchema, config_error, load_toml
from picker.errors import ConfigError
from picker.paths import data_root

__all__ = [
    "BACKENDS", "ONLY", "RIG_SCHEMA", "RigSpec", "check_backend", "entry_error", "find_rig_file",
    "load_rig_spec",
]  # fmt: skip

#: The rigs a rig file can describe.
BACKENDS = ("sim", "hil", "real")

RIG_SCHEMA = TableSchema(
    {
        "backend": Str(choices=BACKENDS),
        "arm": TableSchema(
            {
                "servo_map": Str(),
                "urdf": Str(default=None),
                "port": Str(default=None),
                "baud": Int(ge=1, default=None),
            }
        ),
        "camera": TableSchema(
            {
                "device": OneOf(Int(ge=0), Str(), default=None),
                "size": Pair(Int(ge=1), ordered=False, names=("width", "height"), default=None),
                "intrinsics": Str(default=None),
                "mount": Str(default=None),
            },
            default={},
        ),
        "task": TableSchema(
            {"scene": Str(default=None), "detector": Str(default=None)}, default={}
        ),
        "sim": TableSchema({"truth": Str(default=None), "drawing": Str(default=None)}, default={}),
    }
)


@dataclass(frozen=True)
class RigSpec:
    """One rig: what to build and from which files (paths resolved, not yet read).

    Attributes:
        path: the rig file it came from (None: built from command-line flags alone).
        backend: ``sim``, ``hil`` or ``real``.
        servo_map: the servo map (None: the scene's arm, ``hardware/<arm>.toml``; sim/HIL).
        urdf: the arm description (None: the one the servo map names).
        port: the serial port (real; None: the servo map's).
        baud: the bus baud rate the servos must be set to (None: not checked).
        camera: the real camera: a device index, a video file or a folder of frames.
        size: the camera's image size ``(width, height)`` [px] (None: not checked).
        intrinsics: the camera calibration (real: required; sim/HIL: the controller's
            belief, default the simulated camera's nominal file).
        mount: the hand-eye camera mount (None: real: ``calibration/camera_mount.yaml``
            if it exists; sim/HIL: the URDF's).
        scene: the scene file (None: ``sim/default.toml``).
        detector: a model folder or name, or ``truth`` (None: the shipped ``blocks``).
        truth: sim/HIL: a truth file, or ``random`` (None: the drawings).
        drawing: sim/HIL: the drawn servo map the truth is written against, when
            ``servo_map`` is a calibrated one (``picker bringup`` writes both; None: the
            servo map is the drawing).
        from_flags: the fields a command-line flag set (they override the file's).
    """

    path: Path | None
    backend: str = "sim"
    servo_map: Path | None = None
    urdf: Path | None = None
    port: str | None = None
    baud: int | None = None
    camera: str | None = None
    size: tuple[int, int] | None = None
    intrinsics: Path | None = None
    mount: Path | None = None
    scene: Path | None = None
    detector: str | None = None
    truth: str | None = None
    drawing: Path | None = None
    from_flags: frozenset[str] = field(default_factory=frozenset)


#: Each field's key in the rig file, and the flag that overrides it.
KEYS = {
    "backend": "backend", "servo_map": "arm.servo_map", "urdf": "arm.urdf",
    "port": "arm.port", "baud": "arm.baud", "camera": "camera.device",
    "size": "camera.size", "intrinsics": "camera.intrinsics", "mount": "camera.mount",
    "scene": "task.scene", "detector": "task.detector", "truth": "sim.truth",
    "drawing": "sim.drawing",
}  # fmt: skip
FLAGS = {
    "backend": "--sim/--hil/--port", "servo_map": "--servo-map/--arm", "port": "--port",
    "camera": "--camera", "intrinsics": "--intrinsics", "mount": "--mount",
    "scene": "--scene", "detector": "--detector", "truth": "--truth",
}  # fmt: skip

#: Which entries mean something on which backend (the rest are refused, not ignored).
ONLY = {"truth": ("sim", "hil"), "drawing": ("sim", "hil"), "port": ("real",), "camera": ("real",)}


def find_rig_file(path: str | Path) -> Path:
    """The rig file a user names: as given, else the same path among the shipped rigs
    (``rigs/sim_arm4/rig.toml`` from an installed wheel, from any folder)."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    shipped = data_root().joinpath(*p.parts)
    return shipped if shipped.exists() else p


def load_rig_spec(path: str | Path) -> RigSpec:
    """Read and check a rig file: its keys and types, each named file there, and which
    entries go with its backend. The files themselves are read by ``check_rig``.

    Raises:
        ConfigError: naming the rig file, the key and the value.

    Example:
        >>> from picker.paths import data_root
        >>> spec = load_rig_spec(data_root() / "rigs" / "sim_arm4" / "rig.toml")
        >>> spec.backend, spec.servo_map.name
        ('sim', 'arm4.toml')
    """
    path = find_rig_file(path)
    doc = load_toml(path, RIG_SCHEMA, "rig file")
    folder = path.parent
    arm, cam, task = doc["arm"], doc["camera"], doc["task"]

    def file(table: dict, key: str, section: str, folder_ok: bool = False) -> Path | None:
        value = table[key]
        if value is None:
            return None
        p = Path(os.path.normpath(folder / value))  # "a/../hardware": "hardware" in messages
        if not (p.is_dir() if folder_ok else p.is_file()):
            what = "no such folder" if folder_ok else "no such file"
            raise config_error(path, f"{section}.{key}", f"{value!r}: {what} ({p})")
        return p

    truth = doc["sim"]["truth"]
    detector = task["detector"]
    spec = RigSpec(
        path=path,
        backend=doc["backend"],
        servo_map=file(arm, "servo_map", "arm"),
        urdf=file(arm, "urdf", "arm"),
        port=arm["port"],
        baud=arm["baud"],
        camera=None if cam["device"] is None else str(cam["device"]),
        size=cam["size"],
        intrinsics=file(cam, "intrinsics", "camera"),
        mount=file(cam, "mount", "camera"),
        scene=file(task, "scene", "task"),
        detector=detector
        if detector in (None, "truth")
        else str(file(task, "detector", "task", True)),
        truth=truth if truth in (None, "random") else str(file(doc["sim"], "truth", "sim")),
        drawing=file(doc["sim"], "drawing", "sim"),
    )
    check_backend(spec)
    return spec


def check_backend(spec: RigSpec) -> None:
    """Refuse the entries its backend cannot use (a truth on the real arm, a port on the
    simulator, no intrinsics on the real arm), naming where each came from."""
    for name, backends in ONLY.items():
        if getattr(spec, name) is not None and spec.backend not in backends:
            raise entry_error(spec, name, f"only for {' or '.join(backends)}, not {spec.backend}")
    if spec.backend == "real" and spec.intrinsics is None:
        raise entry_error(spec, "intrinsics", "the real arm needs the camera's calibration file")
    if spec.backend == "real" and spec.detector == "truth":
        raise entry_error(spec, "detector", "'truth' needs a simulated camera (sim or hil)")


def entry_error(spec: RigSpec, name: str, problem: str) -> ConfigError:
    """The error for field ``name``: naming the rig file and its key, or the flag that
    set it (``--mount: ...``)."""
    if spec.path is None or name in spec.from_flags:
        return ConfigError(FLAGS.get(name, f"--{name}"), problem)
    return config_error(spec.path, KEYS[name], problem)
