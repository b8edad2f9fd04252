"""Can the arm pick this block and place it in its bin? Checked before anything moves.

A block is feasible when the camera can look down on it from the approach height (where
the alignment ends), the grasp pose (tool at the block's centre, approach straight
down), the pre-grasp pose above it and the place pose above its bin are all reachable
within the joint limits and clear of the table, and, on an arm without a wrist roll, when
the jaws that the waist angle imposes meet the block's faces within the gripper's yaw
tolerance (the block's yaw relative to the jaws, modulo 90 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from picker.errors import UnreachableError
from picker.task.locate import wrap_quarter
from picker.task.motion import Mover, UnsafeCommandError, tool_down


@dataclass(frozen=True)
class Feasibility:
    ok: bool
    reason: str = ""
    jaw_yaw: float = 0.0  # tool yaw of the grasp [rad]


def tool_yaw(T: np.ndarray) -> float:
    """Yaw [rad] of a downward tool pose's x axis about the world z axis."""
    return math.atan2(T[1, 0], T[0, 0])


def grasp_yaw(block_yaw: float | None, q_yaw_ref: float) -> float:
    """The jaw yaw for a block: its edge direction nearest ``q_yaw_ref`` (modulo 90 deg)."""
    if block_yaw is None:
        return q_yaw_ref
    return q_yaw_ref + wrap_quarter(block_yaw - q_yaw_ref)


def check_block(
    mover: Mover,
    xy: np.ndarray,
    block_yaw: float | None,
    block_side: float,
    bin_xy: np.ndarray,
    q0: np.ndarray,
) -> Feasibility:
    """Whether the block at ``xy`` (base frame, m) can be grasped and placed at ``bin_xy``."""
    cfg = mover.cfg
    radial = math.atan2(xy[1], xy[0])
    yaw = grasp_yaw(block_yaw, radial)
    z_grasp = block_side / 2
    poses = {
        "grasp": tool_down(xy[0], xy[1], z_grasp, yaw),
        "pre-grasp": tool_down(xy[0], xy[1], block_side + cfg.pregrasp_clearance, yaw),
        "place": tool_down(bin_xy[0], bin_xy[1], block_side / 2 + cfg.place_clearance, yaw),
    }
    try:  # the alignment ends with the camera above the block: the arm must get there
        mover.solve_camera_above(np.asarray(xy, float), block_side + cfg.approach_height, q0)
    except UnreachableError as e:
        return Feasibility(False, f"camera pose above the block out of reach ({e.residual:.3f})")
    q = q0
    jaw = yaw
    for name, T in poses.items():
        try:
            T, q = mover.quarter_pose(T, q)
            mover.check(q, name)
        except UnreachableError as e:
            return Feasibility(False, f"{name} pose out of reach (residual {e.residual:.3f})")
        except UnsafeCommandError as e:
            return Feasibility(False, str(e))
        if name == "grasp":
            jaw = tool_yaw(mover.model.fk(q, "tool"))
            if block_yaw is not None:
                off = abs(wrap_quarter(block_yaw - jaw))
                if off > cfg.yaw_tolerance:
                    return Feasibility(
                        False,
                        f"block turned {math.degrees(off):.0f} deg from the jaws (at most "
                        f"{math.degrees(cfg.yaw_tolerance):.0f} deg without a wrist roll)",
                    )
    return Feasibility(True, "", jaw)
