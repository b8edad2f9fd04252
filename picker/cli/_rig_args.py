"""``--rig FILE``: the rig file option, shared by the commands that build a rig, and the
flags that override its entries.

:func:`rig_spec` turns a command's arguments into one :class:`~picker.rigs.spec.RigSpec`:
the rig file's entries (paths relative to it), then every flag given on the command line
in place of the entry it names (``--mount`` for ``camera.mount``, ``--sim``/``--hil``/
``--port`` for ``backend``, ...), paths as given (relative to the working folder). A
command passes only the flags it has; one it lacks stays the file's.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from picker.rigs.spec import ONLY, RigSpec, check_backend, load_rig_spec

__all__ = [
    "RIG_HELP",
    "add_backend_options",
    "add_rig_option",
    "fill_arm_args",
    "fill_camera_args",
    "rig_spec",
]

RIG_HELP = (
    "a rig file (rigs/NAME/rig.toml: backend, arm, port and baud, servo map, camera, "
    "intrinsics, mount, scene, detector, truth; paths relative to it), checked whole "
    "before the rig opens; flags given beside it override its entries"
)

#: Flags that name a file (paths, relative to the working folder).
_PATHS = ("servo_map", "intrinsics", "mount", "scene")
#: Flags taken as given.
_VALUES = ("camera", "detector", "truth")

#: The real arm's servo map without a rig file or --servo-map.
DEFAULT_SERVO_MAP = "hardware/arm4.toml"


def add_rig_option(p: argparse.ArgumentParser) -> None:
    """Add ``--rig FILE``."""
    p.add_argument("--rig", metavar="FILE", help=RIG_HELP)


def add_backend_options(p: argparse.ArgumentParser) -> None:
    """Add ``--rig``, the backend (``--sim | --hil | --port P``) and ``--camera``: the
    flags of a command that runs on any rig (``run``, ``detector collect``)."""
    add_rig_option(p)
    where = p.add_mutually_exclusive_group()
    where.add_argument("--sim", action="store_true", help="simulated arm and camera (default)")
    where.add_argument("--hil", action="store_true", help="real driver, emulated servo bus")
    where.add_argument("--port", help="the real arm's serial port, e.g. /dev/ttyUSB0")
    p.add_argument("--camera", help="real camera: device index, video or folder (default: 0)")


def rig_spec(args: argparse.Namespace) -> RigSpec:
    """The rig the arguments describe: ``--rig``'s file (if any) with the flags given on
    top; without one, the flags alone (defaults: the simulated arm of the scene's arm).

    Raises:
        ConfigError: the rig file is bad, or an entry does not go with the backend (a
            truth on the real arm), naming the file and key or the flag.
    """
    rig = getattr(args, "rig", None)
    base = load_rig_spec(rig) if rig else RigSpec(path=None)
    over: dict[str, Any] = {}
    if getattr(args, "port", None):
        over["backend"], over["port"] = "real", args.port
    elif getattr(args, "hil", False):
        over["backend"] = "hil"
    elif getattr(args, "sim", False):
        over["backend"] = "sim"
    backend = over.get("backend", base.backend)
    if backend != base.backend:  # the file's entries for its own backend do not carry over
        over.update({k: None for k, bs in ONLY.items() if backend not in bs and k not in over})
    arm = getattr(args, "arm", None)
    if arm and backend != "real":  # --arm: an arm description in hardware/ (sim, HIL)
        from picker.paths import data_path

        over["servo_map"] = data_path("hardware", f"{arm}.toml")
    for name in _PATHS + _VALUES:
        value = getattr(args, name, None)
        if value is not None:
            over[name] = Path(value) if name in _PATHS else value
    spec = replace(
        base, **over, from_flags=base.from_flags | {k for k, v in over.items() if v is not None}
    )
    if spec.backend == "real" and spec.servo_map is None:
        spec = replace(spec, servo_map=Path(DEFAULT_SERVO_MAP))
    check_backend(spec)
    return spec


def fill_arm_args(args: argparse.Namespace) -> None:
    """For the arm tools (``hw status|jog|torque``, ``calibrate joints``, ``calibrate
    hand-eye --live``): ``args.servo_map`` and ``args.port`` filled in from ``--rig`` where
    the flags are not given (else the defaults: ``hardware/arm4.toml``, the map's port),
    the servo map read and checked against the rig's baud before the port opens.

    Raises:
        ConfigError: the rig file or the servo map is bad, or the baud rates differ.
    """
    from picker.rigs.checks import rig_servo_map

    rig = getattr(args, "rig", None)
    spec = load_rig_spec(rig) if rig else RigSpec(path=None)
    if args.servo_map is not None:
        spec = replace(
            spec, servo_map=Path(args.servo_map), from_flags=spec.from_flags | {"servo_map"}
        )
    elif spec.servo_map is None:
        spec = replace(spec, servo_map=Path(DEFAULT_SERVO_MAP))
    args.servo_map = str(rig_servo_map(spec, "arm4").path)
    if args.port is None:
        args.port = spec.port


def fill_camera_args(args: argparse.Namespace, intrinsics: str | None = None) -> None:
    """For the camera tools (``calibrate camera --live``, ``calibrate hand-eye --live``):
    ``args.device`` from ``--rig``'s ``camera.device`` where ``--device`` is not given
    (else ``0``), and the attribute named ``intrinsics`` (e.g. ``calibration``) from its
    ``camera.intrinsics``.

    Raises:
        ConfigError: the rig file is bad.
    """
    rig = getattr(args, "rig", None)
    spec = load_rig_spec(rig) if rig else RigSpec(path=None)
    if args.device is None:
        args.device = spec.camera if spec.camera is not None else "0"
    if intrinsics and getattr(args, intrinsics) is None and spec.intrinsics is not None:
        setattr(args, intrinsics, str(spec.intrinsics))
