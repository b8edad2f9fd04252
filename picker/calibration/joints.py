"""Joint calibration by hand-guiding: each joint's zero offset and range of motion.

With torque off, the user moves one joint at a time to its zero pose and to both ends of its
travel; the present position at each prompt is recorded. The zero pose's ticks become the
joint's ``zero_offset_ticks``; the two ends, in radians from that zero, shrunk by a safety
margin, become ``limits_rad``. The direction stays as the servo map has it. The servo map is
rewritten atomically with the previous file kept as ``<file>.bak``.

The prompts are a callback, so the procedure runs the same with a person at the keyboard
(``input``) and in a test that moves emulated servos between prompts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

from picker.dynamixel.servo_map import ServoMap, save_servo_map
from picker.errors import PickerError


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
    arm.open()
    arm.disable()  # hand-guiding: the servos must be limp
    names = list(joints) if joints else list(arm.servo_map.joint_names)
    by_name = {j.name: j for j in arm.servo_map.joints}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise CalibrationError(f"unknown joints {unknown}; joints: {list(by_name)}")
    out = []
    for name in names:
        sid = by_name[name].id
        prompt(f"Move joint '{name}' (servo {sid}) to its zero pose, then press Enter.")
        zero = arm.present_ticks()[sid]
        prompt(f"Move joint '{name}' to one end of its travel, then press Enter.")
        a = arm.present_ticks()[sid]
        prompt(f"Move joint '{name}' to the other end of its travel, then press Enter.")
        b = arm.present_ticks()[sid]
        out.append(joint_calibration(arm.servo_map, name, zero, (a, b), margin_rad=margin_rad))
    return out


def apply_calibration(servo_map: ServoMap, results: Sequence[JointCalibration]) -> ServoMap:
    """A copy of the servo map with the recorded zero offsets and limits."""
    out = servo_map
    by_name = {j.name: j for j in servo_map.joints}
    for r in results:
        out = out.with_joint(
            replace(by_name[r.name], zero_offset_ticks=r.zero_offset_ticks, limits_rad=r.limits_rad)
        )
    return out


def write_calibration(
    servo_map: ServoMap, results: Sequence[JointCalibration], path: str | Path | None = None
) -> tuple[ServoMap, Path | None]:
    """Write the calibrated servo map atomically, keeping the previous file as ``.bak``.

    Args:
        path: where, default the servo map's own file.

    Returns:
        (the new servo map, the backup's path or None when there was no previous file).
    """
    new = apply_calibration(servo_map, results)
    target = Path(path) if path is not None else servo_map.path
    backup = save_servo_map(new, target)
    return replace(new, path=target), backup
