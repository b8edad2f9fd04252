"""A lower bound for the block cycle: the task's own moves at the servos' limits.

``picker bench pick`` times each placed block's cycle (its states' time plus its share of
the survey). The bound takes the same joint-space path, every point-to-point move the task
sent (``Arm.move_to``: approach, look closer, pre-grasp, each Cartesian waypoint of the
descents and rises, transport, home and survey poses), and times each move as the fastest
a position servo can make it, starting and ending at rest. For one joint travelling
``d = |q_to - q_from|`` [rad] under velocity limit ``v`` [rad/s] and acceleration limit
``a`` [rad/s^2] (``hardware/*.toml``), the trapezoidal profile takes::

    t(d) = d / v + v / a        if d >= v^2 / a   (accelerate, cruise at v, decelerate)
    t(d) = 2 sqrt(d / a)        otherwise         (triangle: never reaches v)

The joints move independently (each Dynamixel runs its own profile), so a move takes
``max_i t_i(d_i)``. Where the task passes waypoints without stopping (the Cartesian lines of
:meth:`~picker.task.motion.Mover.follow`), the motion from rest to rest counts as one, with
``d_i`` the joint's whole travel through the waypoints, ``D_i = sum_k |dq_ik|``: a joint
starting and ending at rest, with ``|v| <= v`` and ``|dv/dt| <= a``, has ``|v(t)| <=
min(v, a t, a (T - t))``, so it covers at most the trapezoid's distance in a time T, and
``T >= t(D_i)``. A path is the sum over its motions: the bound stops where the task stops
(it is the bound of *these* moves, not of another path). The gripper's
close and open add ``2 (o_max - side) / v_o`` per block, the fingers' travel from fully open
to the block's width and back at their top speed ``v_o = v_g o_max / span`` [m/s] (the
gripper servo's velocity limit through its span; no acceleration phase, as the simulated
gripper moves, so the term stays a lower bound there too).

What the bound leaves out, each taking time in the task: the alignment (the arm is at the
aligned pose the instant the approach ends), every camera frame waited for (detection, the
close look), the settling of servo lag and tick tolerance, and the gripper's settle pause.
A block's bound is its moves plus the gripper term plus an equal share of the moves that
belong to no block (home and survey poses), as the bench shares the survey time.

Example:
    >>> round(trapezoid_time(1.0, 2.0, 8.0), 3)    # 1 rad at 2 rad/s, 8 rad/s^2
    0.75
    >>> round(trapezoid_time(0.125, 2.0, 8.0), 3)  # too short to reach 2 rad/s
    0.25
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from picker.dynamixel.servo_map import ServoMap
from picker.interfaces import Arm

__all__ = [
    "MoveLog",
    "cycle_bounds",
    "gripper_time",
    "move_time",
    "path_time",
    "record_moves",
    "trapezoid_time",
]


def trapezoid_time(d: float, v: float, a: float) -> float:
    """Least time [s] to travel ``d`` [rad] from rest to rest within ``v`` and ``a``
    (module docstring's ``t(d)``)."""
    d = abs(float(d))
    if not (v > 0 and a > 0):
        raise ValueError(f"velocity and acceleration limits must be positive, got {v}, {a}")
    if d >= v * v / a:
        return d / v + v / a
    return 2.0 * math.sqrt(d / a)


def move_time(q_from: np.ndarray, q_to: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
    """One point-to-point move [s]: the slowest joint's trapezoid, ``max_i t_i(d_i)``."""
    d = np.abs(np.asarray(q_to, float) - np.asarray(q_from, float))
    return max(
        (
            trapezoid_time(float(di), float(vi), float(ai))
            for di, vi, ai in zip(d, v, a, strict=True)
        ),
        default=0.0,
    )


def path_time(qs: list[np.ndarray], v: np.ndarray, a: np.ndarray) -> float:
    """A path through ``qs`` (the first is where it starts), stopping at each point [s]."""
    return sum(move_time(p, q, v, a) for p, q in zip(qs, qs[1:], strict=False))


def gripper_time(servo_map: ServoMap, side: float) -> float:
    """The gripper's close on a block of ``side`` [m] and its open again, at top speed [s]:
    ``2 (o_max - side) / v_o`` (module docstring)."""
    g = servo_map.gripper
    span_rad = abs(g.open_ticks - g.closed_ticks) * g.tick_rad
    speed = g.max_velocity * g.max_opening / span_rad  # m/s
    return 2.0 * max(0.0, g.max_opening - side) / speed


@dataclass
class MoveLog:
    """The motions a task sent, each ``(key, [q_0, ..., q_k])`` from rest to rest (a move
    is two points; a passed waypoint adds one); key names the block whose cycle it belongs
    to (None: no block's, e.g. home and survey poses)."""

    moves: list[tuple[str | None, list[np.ndarray]]] = field(default_factory=list)
    _open: list[np.ndarray] | None = None  # waypoints passed since the last stop

    def times(self, v: np.ndarray, a: np.ndarray) -> dict[str | None, float]:
        """Each key's motions at the limits [s] (module docstring: ``max_i t(D_i)`` each)."""
        out: dict[str | None, float] = {}
        for key, qs in self.moves:
            travel = np.sum(np.abs(np.diff(np.asarray(qs, float), axis=0)), axis=0)
            out[key] = out.get(key, 0.0) + move_time(np.zeros_like(travel), travel, v, a)
        return out


def record_moves(
    arm: Arm, key: Callable[[], str | None], skip: Callable[[], bool] = lambda: False
) -> MoveLog:
    """Log every motion sent to ``arm`` from now on, with ``key()`` at the time it starts.

    ``arm.move_to`` ends a motion (it waits for the arm to stop); an ``arm.command_positions``
    outside a ``move_to`` is a waypoint passed on the way (unless ``skip()``: e.g. the
    aligner's commands, as the bound lets the alignment take no time). The start of a motion
    is the arm's last joint reading (the task reads the joints before each move it checks,
    and the aligner every cycle), so no extra bus read is made and the clock is not touched.
    The arm's methods are wrapped on the instance.
    """
    log = MoveLog()
    read, move_to, command = arm.read_positions, arm.move_to, arm.command_positions
    last: list[np.ndarray | None] = [None]  # no reading yet: the first motion reads one
    in_move = [False]

    def read_positions() -> np.ndarray:
        q = read()
        last[0] = np.asarray(q, float)
        return q

    def start() -> list[np.ndarray]:
        if log._open is None:
            q0 = last[0] if last[0] is not None else np.asarray(read(), float)
            log._open = [q0.copy()]
            log.moves.append((key(), log._open))
        return log._open

    def command_positions(q: np.ndarray) -> None:
        if not in_move[0] and not skip():
            start().append(np.asarray(q, float).copy())
        command(q)

    def move(q: np.ndarray, **kw: float) -> np.ndarray:
        start().append(np.asarray(q, float).copy())
        log._open = None
        in_move[0] = True
        try:
            out = move_to(q, **kw)
        finally:
            in_move[0] = False
        last[0] = np.asarray(out, float)
        return out

    arm.read_positions = read_positions  # type: ignore[method-assign]
    arm.command_positions = command_positions  # type: ignore[method-assign]
    arm.move_to = move  # type: ignore[method-assign]
    return log


def cycle_bounds(log: MoveLog, placed: list[str], servo_map: ServoMap, side: float) -> list[float]:
    """The bound of each placed block's cycle [s], in the order of ``placed`` (names).

    Its moves at the limits, plus :func:`gripper_time`, plus ``1 / len(placed)`` of the
    moves of no block (module docstring).
    """
    if not placed:
        return []
    v = np.array([j.max_velocity for j in servo_map.joints])
    a = np.array([j.max_acceleration for j in servo_map.joints])
    t = log.times(v, a)
    share = t.get(None, 0.0) / len(placed)
    grip = gripper_time(servo_map, side)
    return [t.get(name, 0.0) + grip + share for name in placed]
