"""The gripper's part of the *joints* step: its closed and open ticks, hand-guided.

A horn mounted off moves the gripper's ticks as it moves a joint's: the fingers touching
read ``closed_ticks + offset``, fully open ``open_ticks + offset``, and the task's grasp
check (the fingers' measured opening) is wrong by the offset. With torque off the person
closes the fingers until they touch, then opens them to their stop; the two readings are
the new ``closed_ticks`` and ``open_ticks``, and ``zero_offset_ticks`` moves with them.
The servo map in the rig folder is rewritten with only those three keys changed.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import tomlkit

from picker.calibration.joints import CalibrationError
from picker.dynamixel.servo_map import ServoMap, load_servo_map
from picker.errors import ConfigError
from picker.fileio import atomic_write_text

__all__ = ["calibrate_gripper", "write_gripper"]


class _TickArm(Protocol):
    def present_ticks(self) -> dict[int, int]: ...


def calibrate_gripper(
    arm: _TickArm, prompt: Callable[[str], object], servo_map: ServoMap
) -> tuple[int, int]:
    """``(closed, open)`` ticks as the gripper reads them at its two marks (torque off).

    Raises:
        CalibrationError: the fingers read the same, or open the other way than the map.
    """
    g = servo_map.gripper
    prompt(f"Close the gripper (servo {g.id}) until its fingers touch, then press Enter.")
    closed = arm.present_ticks()[g.id]
    prompt(f"Open the gripper (servo {g.id}) to its stop, then press Enter.")
    opened = arm.present_ticks()[g.id]
    if (opened - closed) * (g.open_ticks - g.closed_ticks) <= 0:
        raise CalibrationError(
            f"gripper: closed at tick {closed}, open at {opened}, but {servo_map.path} opens "
            f"from {g.closed_ticks} to {g.open_ticks}: were the fingers moved?"
        )
    return closed, opened


def write_gripper(path: Path, drawing: ServoMap, closed: int, opened: int) -> ServoMap:
    """Rewrite the gripper's ticks in the servo map at ``path`` (atomically; the new text
    is loaded back from a scratch file first).

    Raises:
        CalibrationError: the map would not load (nothing written).
    """
    g = drawing.gripper
    doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    t = doc["gripper"]
    t["zero_offset_ticks"] = g.zero_offset_ticks + closed - g.closed_ticks  # type: ignore[index]
    t["closed_ticks"], t["open_ticks"] = closed, opened  # type: ignore[index]
    text = tomlkit.dumps(doc)
    scratch = path.with_name(f".{path.name}.check")
    try:
        atomic_write_text(scratch, text)
        load_servo_map(scratch)
    except ConfigError as e:
        raise CalibrationError(f"{path}: the gripper's ticks would not load: {e}") from None
    finally:
        scratch.unlink(missing_ok=True)
    atomic_write_text(path, text)
    return load_servo_map(path)
