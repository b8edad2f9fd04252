"""Kinematic grasping: which block sits between the fingers, attach on close, drop on open.

Shared by the in-process simulated arm and the hardware-in-the-loop rig (where the
emulated servos move the fingers), so both obey the same rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from picker.geometry import inv_T, make_T, rot_z, transform_points
from picker.sim.world import Block, World


@dataclass(frozen=True)
class GraspTolerance:
    """How well a block must sit between the fingers for the grasp to hold."""

    lateral: float = 0.008  # m, block centre off the tool axis
    depth: tuple[float, float] = (-0.035, 0.004)  # m, block centre along the approach axis
    yaw_deg: float = 20.0  # block edges vs the finger faces, modulo 90 deg
    tilt_deg: float = 20.0  # approach axis vs straight down


class Grasp:
    """The grasp state of one gripper over one world."""

    def __init__(self, world: World, tolerance: GraspTolerance | None = None) -> None:
        self.world = world
        self.tol = tolerance or GraspTolerance()
        self.held: Block | None = None
        self._T_tool_block = np.eye(4)

    def between_fingers(self, T_world_tool: np.ndarray) -> Block | None:
        """The free block the closing fingers would close on, if any."""
        tilt = math.degrees(math.acos(np.clip(-T_world_tool[2, 2], -1, 1)))
        if tilt > self.tol.tilt_deg:
            return None
        T_tool_world = inv_T(T_world_tool)
        for b in self.world.blocks:
            if b.in_bin is not None or b.held:
                continue
            centre_w = transform_points(b.T_world_block, [[0.0, 0.0, -b.side / 2]])
            c = transform_points(T_tool_world, centre_w)[0]
            if math.hypot(c[0], c[1]) > self.tol.lateral:
                continue
            if not self.tol.depth[0] <= c[2] <= self.tol.depth[1]:
                continue
            # finger faces are normal to tool x; block edges along its own x/y
            R_tool_block = T_tool_world[:3, :3] @ b.T_world_block[:3, :3]
            yaw = math.degrees(math.atan2(R_tool_block[1, 0], R_tool_block[0, 0]))
            if abs((yaw + 45.0) % 90.0 - 45.0) <= self.tol.yaw_deg:
                return b
        return None

    def update(self, T_world_tool: np.ndarray, opening: float, closing: bool) -> float:
        """Advance the grasp for new finger positions; returns the opening the fingers reach.

        Args:
            T_world_tool: the tool pose now.
            opening: where the fingers would be without a block in the way [m].
            closing: the gripper is driven towards closed.
        """
        if self.held is None:
            if closing:
                block = self.between_fingers(T_world_tool)
                if block is not None and opening <= block.side:
                    self._attach(block, T_world_tool)
                    return block.side  # the fingers stop on the block's faces
            return opening
        if not closing and opening > self.held.side + 0.001:
            self.release()
            return opening
        self.held.T_world_block = T_world_tool @ self._T_tool_block
        return max(opening, self.held.side)

    def _attach(self, block: Block, T_world_tool: np.ndarray) -> None:
        self.held = block
        block.held = True
        self._T_tool_block = inv_T(T_world_tool) @ block.T_world_block

    def release(self) -> None:
        """Drop the held block to the table where it is (into the bin under it, if any)."""
        b = self.held
        if b is None:
            return
        x, y = b.T_world_block[0, 3], b.T_world_block[1, 3]
        b.T_world_block = make_T(rot_z(b.yaw), [x, y, b.side])
        b.held = False
        bin_ = self.world.bin_at(np.array([x, y]))
        b.in_bin = bin_.name if bin_ is not None else None
        self.held = None
