"""A rig's files read and checked against each other, before anything opens.

:func:`check_rig` reads what a :class:`~picker.rigs.spec.RigSpec` names and refuses, naming
the rig file's entry (or the flag) and the file:

- a file that is missing or malformed (each loader's own message names its file and key);
- a mismatch: the servo map's baud rate against ``arm.baud``; the URDF against the servo
  map's joints; the intrinsics' image size against ``camera.size`` (and, on a simulated
  rig, against the simulated camera, which renders at its own size); the truth against
  the servo map; the mount against the URDF's camera link;
- a stale file: the camera mount (hand-eye) is solved from joint readings (the servo map's
  zero offsets, the URDF's links) and board poses (the intrinsics), so a mount file
  **older than the servo map, the URDF or the intrinsics** it is used with (by more than
  :data:`STALE_SLACK_S`, file modification times) was computed before one of them changed
  (``picker calibrate joints`` rewrites the servo map): calibrate hand-eye again.
  The intrinsics depend on no other file of the rig, so they are never stale.

The servo IDs against the bus are checked when the real rig opens (the driver pings and
checks the model of every servo before torque comes on: :mod:`picker.rigs.open`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from picker.calibration.mount import apply_mount, calibrated_model, load_mount
from picker.camera import CameraModel, load_camera
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.errors import ConfigError
from picker.kinematics import ArmModel
from picker.paths import data_path, default_scene_path, resolve, sim_camera_path
from picker.rigs.sim import load_rig_parts, rebase_truth, rig_truth
from picker.rigs.spec import RigSpec, entry_error
from picker.sim.scene import Scene, load_scene
from picker.sim.truth import Truth

__all__ = [
    "STALE_SLACK_S", "CheckedRig", "check_rig", "rig_parts", "rig_servo_map", "stale_mount",
]  # fmt: skip

#: How much older [s] a mount may be than a file it was computed from before it is stale
#: (FAT and some network filesystems keep modification times to 2 s).
STALE_SLACK_S = 2.0


@dataclass(frozen=True)
class CheckedRig:
    """What :func:`check_rig` read: everything :func:`~picker.rigs.open.open_rig` builds
    the rig from, so that no file is read twice or after the rig starts opening.

    Attributes:
        model: the controller's arm model (the calibrated mount, if any).
        camera_model: the controller's camera model (None on a simulated rig without
            intrinsics: the simulated camera's nominal one).
        truth: the truth the simulated hardware is built to (None: the drawings).
    """

    spec: RigSpec
    seed: int
    scene: Scene
    servo_map: ServoMap
    model: ArmModel
    camera_model: CameraModel | None
    truth: Truth | None


def check_rig(spec: RigSpec, seed: int = 0) -> CheckedRig:
    """Read every file of ``spec`` and check them against each other (see the module
    docstring); nothing opens.

    Args:
        seed: draws a ``random`` truth.

    Raises:
        ConfigError: the first missing, malformed, mismatched or stale file.
    """
    scene = load_scene(spec.scene if spec.scene is not None else default_scene_path())
    sm = rig_servo_map(spec, scene.arm)
    if spec.urdf is not None:  # the rig's arm description in place of the servo map's
        sm = replace(sm, urdf=spec.urdf)
        try:
            nominal = ArmModel(sm.urdf, sm.joint_names)
        except ConfigError as e:
            raise entry_error(spec, "urdf", f"{e} (for the joints of {sm.path})") from None
    else:
        nominal = ArmModel(sm.urdf, sm.joint_names)
    # user paths as given, else the same name among the shipped data (as the flags did)
    mount = None if spec.mount is None else resolve(spec.mount, "calibration")
    intrinsics = None if spec.intrinsics is None else resolve(spec.intrinsics, "calibration")
    if spec.backend == "real":
        model = calibrated_model(nominal, mount)
    else:  # a hand-eye file of the real arm does not describe the simulator's
        model = nominal if mount is None else apply_mount(nominal, load_mount(mount), mount)
    camera = None
    if intrinsics is not None:
        camera = load_camera(intrinsics)
        _check_size(spec, camera, intrinsics)
    elif spec.size is not None and spec.backend != "real":
        _check_size(spec, load_camera(sim_camera_path()), sim_camera_path())
    if mount is not None:
        stale_mount(spec, mount, [("servo map", sm.path), ("URDF", sm.urdf)]
                    + ([("intrinsics", intrinsics)] if intrinsics is not None else []))  # fmt: skip
    truth = None
    if spec.truth is not None:
        # a calibrated servo map (picker bringup) beside the drawn one the truth is of
        drawing = sm if spec.drawing is None else load_servo_map(spec.drawing)
        truth = rig_truth(spec.truth, scene, drawing, seed)
        if drawing is not sm:
            truth = rebase_truth(truth, drawing, sm)
    return CheckedRig(spec, seed, scene, sm, model, camera, truth)


def rig_parts(
    backend: str = "sim",
    scene: str | Path | Scene | None = None,
    seed: int = 0,
    *,
    arm: str | ServoMap | None = None,
) -> CheckedRig:
    """A simulated rig's parts from memory, not from a rig file: the nominal ones, as
    :func:`check_rig` reads them for a spec without files, for a tool to change before
    :func:`~picker.rigs.open.open_rig` builds the rig (a benchmark's perturbed beliefs or
    drawn truth, a drawn scene, the limp arm's open travel).

    Args:
        backend: ``sim`` or ``hil``.
        scene: a scene file or Scene (default ``sim/default.toml``).
        arm: an arm description's name in ``hardware/`` (default: the scene's) or a servo map.

    Example:
        >>> from dataclasses import replace
        >>> parts = rig_parts("sim", seed=3)
        >>> parts.servo_map.path.name, parts.truth is None
        ('arm4.toml', True)
        >>> replace(parts, model=parts.model).seed   # then open_rig(...) builds it
        3
    """
    if backend not in ("sim", "hil"):
        raise ValueError(f"rig_parts: backend {backend!r}: sim or hil")
    scene, sm, model, camera = load_rig_parts(scene, arm, None)
    return CheckedRig(RigSpec(None, backend), seed, scene, sm, model, camera, None)


def rig_servo_map(spec: RigSpec, arm: str) -> ServoMap:
    """The servo map ``spec`` names (None: ``hardware/<arm>.toml``), read and checked
    against its ``baud``.

    Raises:
        ConfigError: the map is bad, or a servo of it is set to another baud rate.
    """
    if spec.servo_map is None:
        path = data_path("hardware", f"{arm}.toml")
    else:
        path = resolve(spec.servo_map, "hardware")
    sm = load_servo_map(path)
    if spec.baud is not None:
        other = [f"{s.name} (ID {s.id}) {s.baud}" for s in sm.servos if s.baud != spec.baud]
        if other:
            raise entry_error(
                spec, "baud", f"{spec.baud}, but {sm.path} sets {', '.join(other)} baud"
            )
    return sm


def _check_size(spec: RigSpec, camera: CameraModel, source: Path) -> None:
    """``camera.size`` against the intrinsics (``camera``, read from ``source``); a
    simulated rig's intrinsics against the simulated camera (it renders at its own size)."""
    size = (camera.width, camera.height)
    if spec.size is not None and tuple(spec.size) != size:
        w, h = spec.size
        raise entry_error(
            spec, "size", f"{w}x{h}, but {source} is calibrated for {size[0]}x{size[1]} images"
        )
    if spec.backend != "real" and spec.intrinsics is not None:
        sim = load_camera(sim_camera_path())
        if size != (sim.width, sim.height):
            raise entry_error(
                spec,
                "intrinsics",
                f"{source} is for {size[0]}x{size[1]} images; the simulated camera renders "
                f"{sim.width}x{sim.height}",
            )


def stale_mount(spec: RigSpec, mount: Path, sources: list[tuple[str, Path]]) -> None:
    """Refuse a mount file older than a file it was computed from (module docstring).

    Args:
        sources: what the mount was computed from: (what, file) pairs.

    Raises:
        ConfigError: naming the mount, the newer file and how much newer it is.
    """
    t_mount = mount.stat().st_mtime
    for what, src in sources:
        newer = Path(src).stat().st_mtime - t_mount
        if newer > STALE_SLACK_S:
            raise entry_error(
                spec,
                "mount",
                f"{mount} is stale: the {what} {src} changed {newer:.0f} s after it was "
                "computed (run picker calibrate hand-eye again)",
            )
