"""Guarded motion for the task: every command inside the joint limits and above the table.

The task never sends a joint vector straight to the arm. :class:`Mover` checks it first:
within the joint limits, and no fingertip (the tool frame), held block or camera below the
table plus a margin, at the goal and at samples of the straight joint-space path to it.
Vertical moves (descend to a grasp, rise from a bin) go through Cartesian waypoints solved
by IK from one to the next, so the tool travels along a line, not an arc.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from picker.errors import MotionTimeoutError, PickerError, UnreachableError
from picker.geometry import make_T, rot_z
from picker.interfaces import Rig
from picker.poses import R_DOWN, camera_down, reach_camera_pose
from picker.task.config import TaskConfig

#: Tool pointing straight down, tool x along world x at yaw 0 (jaws close along tool x).
R_TOOL_DOWN = np.diag([1.0, -1.0, -1.0])


class UnsafeCommandError(PickerError):
    """A motion the task was about to command would leave the limits or touch the table."""


def tool_down(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """``T_base_tool`` at (x, y, z) [m], approach axis straight down, jaws turned by yaw."""
    return make_T(rot_z(yaw) @ R_TOOL_DOWN, [x, y, z])


class Mover:
    """Checked moves of one rig's arm (see the module docstring).

    Args:
        rig: the backend; its ``model`` is used for IK and the checks.
        cfg: heights, margins, timeouts.
        held_depth: returns how far below the tool frame the bottom of a held block reaches
            [m] (0 when nothing is held), for the table check.
    """

    def __init__(
        self, rig: Rig, cfg: TaskConfig, held_depth: Callable[[], float] | None = None
    ) -> None:
        self.rig, self.cfg = rig, cfg
        self.model = rig.model
        self.held_depth = held_depth or (lambda: 0.0)
        self.yaw_free = not rig.model.has_wrist_roll  # the waist sets the jaw yaw

    def check(self, q: np.ndarray, what: str = "goal") -> None:
        """Raise :class:`UnsafeCommandError` if ``q`` is outside the limits or too low."""
        m = self.model
        q = np.asarray(q, float)
        bad = np.flatnonzero((q < m.lower - 1e-9) | (q > m.upper + 1e-9))
        if bad.size:
            j = int(bad[0])
            raise UnsafeCommandError(
                f"{what}: joint {self.rig.arm.joint_names[j]} at {q[j]:.3f} rad is outside "
                f"its limits [{m.lower[j]:.3f}, {m.upper[j]:.3f}]"
            )
        margin = self.cfg.table_margin
        tool_z = m.fk(q, "tool")[2, 3]
        cam_z = m.fk(q, "camera")[2, 3]
        # a held block may rest on the table (it is lifted from there and put down there)
        checks = [("fingertips", tool_z, margin), ("camera", cam_z, margin)]
        if self.held_depth() > 0:
            checks.append(("held block", tool_z - self.held_depth(), -0.002))
        for name, z, lo in checks:
            if z < lo:
                raise UnsafeCommandError(
                    f"{what}: the {name} would be {z * 1000:.1f} mm above the table "
                    f"(at least {lo * 1000:.1f} mm)"
                )

    def move(self, q: np.ndarray, what: str = "move") -> np.ndarray:
        """Check the path to ``q`` and the goal, then move and wait until the arm arrives."""
        q = np.asarray(q, float)
        q_now = self.rig.arm.read_positions()
        for s in np.linspace(0.0, 1.0, 9)[1:]:
            self.check(q_now + s * (q - q_now), what)
        return self.rig.arm.move_to(q, timeout=self.cfg.move_timeout_s, tol=self.cfg.move_tol)

    def solve_tool(self, T_base_tool: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """Joint angles for a tool pose (rotation about the approach free on a 4-joint arm).

        On a 4-joint arm the waist alone sets the jaws' yaw (the pitch joints turn about
        horizontal axes), so the target's yaw is replaced by the one the waist gives at that
        point: the masked IK would otherwise fight the rotation error through the coupling
        of log6's linear part.

        Raises:
            UnreachableError: out of reach or limits.
        """
        T = np.asarray(T_base_tool, float)
        if self.yaw_free:
            q_ref = np.asarray(q0, float).copy()
            q_ref[0] = 0.0
            R0 = self.model.fk(q_ref, "tool")[:3, :3]
            offset = float(np.arctan2(R0[1, 0], R0[0, 0]))
            yaw = float(np.arctan2(T[1, 3], T[0, 3])) + offset
            T = make_T(rot_z(yaw) @ R_TOOL_DOWN, T[:3, 3])
        return reach_camera_pose(self.model, T, None, q0, "tool", full=not self.yaw_free)

    def quarter_pose(
        self, T_base_tool: np.ndarray, q0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The tool pose turned by a quarter turn or two if need be, and its joint angles.

        A cube looks the same turned by 90 deg about the vertical, so any of the four jaw
        yaws grasps or places it; with a wrist roll, the one nearest the given yaw that the
        joint limits allow is taken (a 4-joint arm has only the one its waist gives).

        Raises:
            UnreachableError: none of the four is reachable.
        """
        T = np.asarray(T_base_tool, float)
        if self.yaw_free:
            return T, self.solve_tool(T, q0)
        err: UnreachableError | None = None
        for k in (0, 1, -1, 2):
            T_k = make_T(rot_z(k * np.pi / 2) @ T[:3, :3], T[:3, 3])
            try:
                return T_k, self.solve_tool(T_k, q0)
            except UnreachableError as e:
                err = e
        assert err is not None
        raise err

    def solve_camera_above(self, xy: np.ndarray, height: float, q0: np.ndarray) -> np.ndarray:
        """Joint angles for the camera ``height`` [m] above the table point ``xy``, looking
        down (best effort for a 4-joint arm)."""
        yaw = float(np.arctan2(xy[1], xy[0]))  # image top away from the base, as in survey
        return reach_camera_pose(
            self.model, camera_down(xy[0], xy[1], height, yaw), None, q0, best_effort=True
        )

    def line(self, T_from: np.ndarray, T_to: np.ndarray, q0: np.ndarray) -> list[np.ndarray]:
        """IK along the straight line between two tool poses of the same orientation."""
        qs, q = [], q0
        for s in np.linspace(0.0, 1.0, self.cfg.descent_steps + 1)[1:]:
            T = T_to.copy()
            T[:3, 3] = (1 - s) * T_from[:3, 3] + s * T_to[:3, 3]
            q = self.solve_tool(T, q)
            qs.append(q)
        return qs

    def follow(self, qs: list[np.ndarray], what: str) -> np.ndarray:
        """Move through waypoints (each checked), stopping only at the last.

        An intermediate waypoint is passed, not stopped at: the next goal is sent once
        every joint has covered half its way to it (or is within ``move_tol``, the
        tolerance of a move's arrival), so the servos' own profiles, within their velocity
        and acceleration limits, carry the arm on; stopping and settling at each cost a
        ramp down and up per waypoint. The waypoints are close (a line's are 1-2 cm apart),
        so the tool stays within a millimetre or so of the line.
        """
        q = self.rig.arm.read_positions()
        for q_next in qs[:-1]:
            q = self._pass(q_next, what)
        return self.move(qs[-1], what) if qs else q

    def _pass(self, q: np.ndarray, what: str) -> np.ndarray:
        """Send ``q`` (path checked, as :meth:`move`) and wait until every joint has covered
        half its way there or is within ``move_tol`` of it; returns the reading then."""
        arm, clock, cfg = self.rig.arm, self.rig.clock, self.cfg
        q = np.asarray(q, float)
        q_now = arm.read_positions()
        for s in np.linspace(0.0, 1.0, 9)[1:]:
            self.check(q_now + s * (q - q_now), what)
        arm.command_positions(q)
        tol = np.maximum(cfg.move_tol, 0.5 * np.abs(q - q_now))
        t0 = clock.now()
        while np.any((off := np.abs(q_now - q)) > tol):
            if clock.now() - t0 >= cfg.move_timeout_s:
                j = int(np.argmax(off))
                name = arm.joint_names[j]
                raise MotionTimeoutError(name, float(q_now[j]), float(q[j]), cfg.move_timeout_s)
            clock.sleep(0.01)
            q_now = arm.read_positions()
        return q_now


__all__ = ["R_DOWN", "R_TOOL_DOWN", "Mover", "UnreachableError", "UnsafeCommandError", "tool_down"]
