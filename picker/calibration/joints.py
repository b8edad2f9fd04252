"""Joint calibration by hand-guiding: each joint's zero offset and range of motion.

With torque off, the user moves one joint at a time to its zero pose and to both ends of its
travel; the present position at each prompt is recorded. The zero pose's ticks become the
joint's ``zero_offset_ticks``; the two ends, in radians from that zero, shrunk by a safety
margin, become ``limits_rad``. The direction stays as the servo map has it. Everything is
checked before the arm is touched. The servo map is rewritten atomically with the previous
file kept as ``<file>.bak``, changing only the calibrated keys (comments and layout stay),
and only after the new text loads back.

The prompts are a callback, so the procedure runs the same with a person at the keyboard
(``input``) and in a test that moves emulated servos between prompts.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import tomlkit

from picker.config import did_you_mean
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.errors import ConfigError, PickerError
from picker.fileio import atomic_write_text, check_destination


class HandGuidedArm(Protocol):
    """What joint calibration needs of an arm (``picker.hardware.DynamixelArm`` has it);
    a protocol, so that calibration does not depend on the hardware layer."""

    servo_map: ServoMap

    def open(self) -> object: ...
    def disable(self) -> None: ...
    def present_ticks(self) -> dict[int, int]: ...


#: Called with an instruction; returns when the user has done it (``input`` at a terminal).
Prompt = Callable[[str], object]


class CalibrationError(PickerError):
    """The recorded poses do not make a usable calibration (the message says which joint)."""


@dataclass(frozen=True)
class JointCalibration:
    """What was recorded for one joint.

    Attributes:
        name: the joint.
        servo_id: its servo.
        zero_offset_ticks: ticks at the zero pose.
        end_ticks: ticks at the two ends of travel, in the order recorded.
        limits_rad: the new joint limits (ends minus the margin), min < 0 < max.
    """

    name: str
    servo_id: int
    zero_offset_ticks: int
    end_ticks: tuple[int, int]
    limits_rad: tuple[float, float]


def joint_calibration(
    servo_map: ServoMap,
    name: str,
    zero_ticks: int,
    end_ticks: tuple[int, int],
    *,
    margin_rad: float = 0.05,
) -> JointCalibration:
    """Zero offset and limits of one joint from the ticks recorded at its poses.

    Raises:
        CalibrationError: the zero is not strictly inside the range, or the margin eats it.
    """
    joint = next((j for j in servo_map.joints if j.name == name), None)
    if joint is None:
        raise CalibrationError(
            f"no joint {name!r} in {servo_map.path}; joints: {', '.join(servo_map.joint_names)}"
        )
    res = joint.resolution
    if not 0 <= zero_ticks < res:
        raise CalibrationError(f"joint {name}: zero at tick {zero_ticks}, outside 0..{res - 1}")
    per_tick = 2 * math.pi / res
    ends = sorted(joint.direction * (t - zero_ticks) * per_tick for t in end_ticks)
    lo, hi = ends[0] + margin_rad, ends[1] - margin_rad
    if not lo < 0.0 < hi:
        raise CalibrationError(
            f"joint {name}: the zero pose (tick {zero_ticks}) must lie inside the range "
            f"recorded (ticks {end_ticks[0]} and {end_ticks[1]}) by more than the "
            f"{margin_rad:.3f} rad margin; got limits [{lo:.3f}, {hi:.3f}] rad"
        )
    end_pair = (int(end_ticks[0]), int(end_ticks[1]))
    return JointCalibration(name, joint.id, int(zero_ticks), end_pair, (lo, hi))


def _ask(prompt: Prompt, text: str) -> None:
    try:
        prompt(text)
    except EOFError:
        raise CalibrationError(
            "the input ended before every pose was recorded (run it at a terminal, or pipe "
            "one line per prompt); nothing was written"
        ) from None


def check_request(
    servo_map: ServoMap, joints: Sequence[str] | None, margin_rad: float
) -> list[str]:
    """The joints to calibrate (default all), once the request is known to be valid.

    Raises:
        CalibrationError: an unknown joint (with a suggestion) or a margin outside
            ``[0, pi/2)``; the arm has not been touched.
    """
    names = list(joints) if joints else list(servo_map.joint_names)
    known = list(servo_map.joint_names)
    unknown = [n for n in names if n not in known]
    if unknown:
        hints = "".join(did_you_mean(n, known) for n in unknown)
        raise CalibrationError(
            f"unknown joints {unknown}{hints}; joints: {known} (the arm was not touched)"
        )
    if not (math.isfinite(margin_rad) and 0 <= margin_rad < math.pi / 2):
        raise CalibrationError(
            f"margin {margin_rad!r} rad: expected 0 <= margin < pi/2 (the arm was not touched)"
        )
    return names


def calibrate_joints(
    arm: HandGuidedArm,
    prompt: Prompt,
    *,
    joints: Sequence[str] | None = None,
    margin_rad: float = 0.05,
) -> list[JointCalibration]:
    """Record zero pose and range of each joint by hand-guiding, torque off.

    Args:
        arm: an arm on the bus (opened here; torque is switched off and left off).
        prompt: shows an instruction and returns when the user has done it.
        joints: which joints, default all of the servo map's, in order.
        margin_rad: kept clear of each recorded end.

    Returns:
        One :class:`JointCalibration` per joint; nothing is written yet
        (see :func:`write_calibration`).
    """
    # Everything is checked before the arm is touched: a typo must not turn torque off.
    names = check_request(arm.servo_map, joints, margin_rad)
    by_name = {j.name: j for j in arm.servo_map.joints}
    arm.open()
    arm.disable()  # hand-guiding: the servos must be limp
    out = []
    for name in names:
        sid = by_name[name].id
        _ask(prompt, f"Move joint '{name}' (servo {sid}) to its zero pose, then press Enter.")
        zero = arm.present_ticks()[sid]
        _ask(prompt, f"Move joint '{name}' to one end of its travel, then press Enter.")
        a = arm.present_ticks()[sid]
        _ask(prompt, f"Move joint '{name}' to the other end of its travel, then press Enter.")
        b = arm.present_ticks()[sid]
        out.append(joint_calibration(arm.servo_map, name, zero, (a, b), margin_rad=margin_rad))
    return out


def calibrated_text(servo_map: ServoMap, results: Sequence[JointCalibration], target: Path) -> str:
    """The servo map file's text with only the calibrated keys changed.

    The document is edited with tomlkit, so comments, layout, key order, relative paths and
    string escapes stay as they were. Only ``zero_offset_ticks`` and ``limits_rad`` of the
    calibrated joints change, and ``[arm] urdf`` when ``target`` is in another folder (so
    that it still points at the same URDF).
    """
    doc = tomlkit.parse(servo_map.path.read_text(encoding="utf-8"))
    tables = {t.get("name"): t for t in doc["joint"]}  # type: ignore[union-attr]
    for r in results:
        t = tables[r.name]
        t["zero_offset_ticks"] = r.zero_offset_ticks
        t["limits_rad"] = [float(r.limits_rad[0]), float(r.limits_rad[1])]
    if target.parent.resolve() != servo_map.path.parent.resolve():
        doc["arm"]["urdf"] = os.path.relpath(servo_map.urdf.resolve(), target.parent.resolve())  # type: ignore[index]
    return tomlkit.dumps(doc)


def write_calibration(
    servo_map: ServoMap, results: Sequence[JointCalibration], path: str | Path | None = None
) -> tuple[ServoMap, Path | None]:
    """Write the calibrated servo map atomically, keeping the previous file as ``.bak``.

    The new text is loaded back (from a scratch file beside the target) before it replaces
    anything: a result the loader would reject is an error and nothing is written.

    Args:
        path: where, default the servo map's own file.

    Returns:
        (the new servo map, the backup's path or None when there was no previous file).

    Raises:
        CalibrationError: the calibrated map would not load (nothing written).
        OutputError: the target cannot be written.
    """
    target = Path(path) if path is not None else servo_map.path
    check_destination(target, (".toml",), what="servo map")
    text = calibrated_text(servo_map, results, target)
    scratch = target.with_name(f".{target.name}.check")
    try:
        atomic_write_text(scratch, text)
        new = load_servo_map(scratch)
    except ConfigError as e:
        raise CalibrationError(
            f"{target}: the calibrated servo map would not load: "
            f"{e.key + ': ' if e.key else ''}{e.problem}; nothing was written"
        ) from None
    finally:
        scratch.unlink(missing_ok=True)
    backup = atomic_write_text(target, text, backup=True)
    return replace(new, path=target), backup
