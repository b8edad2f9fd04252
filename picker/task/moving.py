"""The task on a moving table (the scene's ``[motion]``: a turntable or a belt).

What the survey saw is stale by the time the arm gets there: every position the task keeps
is stamped with the time it was true, and read back through the table's known motion
(:meth:`picker.sim.table_motion.TableMotion.advance`) at the time it is needed:

* the survey's sightings (from frames taken seconds apart) are carried to one time before
  they are merged and planned, and the blocks already reported with them (so a block seen
  again is the same block);
* the camera is sent above where the block will be when the arm arrives (the move's
  duration estimated from the servos' velocity and acceleration limits, :func:`move_time`);
* the alignment tracks (a tracking law, ``TaskConfig.moving_law``, kalman by default; no
  fine phase, which assumes a still scene: :func:`tracking_config`);
* the grasp is an interception (:mod:`picker.task.grasp_step`): the fingers go down, open,
  where the block will be a little after they get there, and close when it arrives.

On a still table (no ``[motion]``) every function here is the identity: the task is the
one it always was.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from picker.arrays import F64
from picker.dynamixel.servo_map import ServoMap
from picker.sim.table_motion import TableMotion
from picker.task.config import TaskConfig
from picker.task.locate import Sighting, wrap_quarter
from picker.task.motion import Mover, tool_down
from picker.task.report import BlockReport
from picker.visual_servo.align import AlignConfig, Aligner
from picker.visual_servo.law_kalman import KalmanLaw
from picker.visual_servo.law_registry import make_law
from picker.visual_servo.servo_law import JointActuation, LawSettings, ServoLaw

#: The tracking law's process noise on a table [(1/s^2)^2 s]: a block carried at a steady
#: speed moves its features at a nearly constant rate, so the Kalman law's filter may trust
#: its velocity estimate longer than the registry's 0.01 (tuned on seed 002's railway,
#: curving at 0.7 rad/s). With 0.01 the estimate of a 1 cm/s block stays under the law's
#: 2-sigma gate and nothing is fed forward (arm5, sim/turntable.toml seed 1: 7 px of lag,
#: no alignment in 10 s); with 1e-4 it aligned all 4 blocks in 1.0-1.2 s.
TABLE_KALMAN_ACCEL = 1e-4

#: Time a move takes to settle within the task's tolerance after the profile ends [s]
#: (the shafts' first-order lag, and the wait's polling).
SETTLE_S = 0.15


def move_time(servo_map: ServoMap, q0: np.ndarray, q1: np.ndarray) -> float:
    """How long the arm takes from ``q0`` to ``q1`` [s]: the slowest joint's trapezoidal
    profile at its velocity and acceleration limits (``d / v + v / a``, or ``2 sqrt(d / a)``
    when it never reaches ``v``), plus :data:`SETTLE_S`.

    Example:
        >>> from picker.dynamixel.servo_map import load_servo_map
        >>> from picker.paths import data_path
        >>> sm = load_servo_map(data_path("hardware", "arm4.toml"))
        >>> round(move_time(sm, np.zeros(4), np.array([0.0, 0.0, 0.0, 0.03])), 3)
        0.26
    """
    t = 0.0
    for j, d in zip(servo_map.joints, np.abs(np.asarray(q1) - np.asarray(q0)), strict=True):
        v, a = j.max_velocity, j.max_acceleration
        t = max(t, d / v + v / a if d > v * v / a else 2.0 * math.sqrt(d / a))
    return t + SETTLE_S


def tracking_config(align: AlignConfig, cfg: TaskConfig) -> AlignConfig:
    """The task's alignment settings on a moving table: the tracking law, no fine phase
    (it stands still and averages frames, which only a still scene allows), aligned
    at 3 px (1 mm at 0.24 m: the interception looks again from close up, and the
    fingers take 8 mm), and the fine phase's damping in the servo law's pseudo-inverse.

    Why the damping: the law now servos all the way in, where the fine phase would have
    stopped the arm. Its joint Jacobian ``L_hat J(q)`` has a nearly blind direction (a
    4-joint arm: shoulder, elbow and wrist pitch together shift the camera along the table
    and tilt it back, so the image hardly moves; smallest singular value about 0.002 of
    3.5), which damped least squares amplifies by ``s / (s^2 + mu^2)``: 400 at the
    servo's mu = 0.001, 19 at the fine phase's 0.01, the other directions (s >= 0.1) as
    they were. At 400, 0.3 px of noise saturated the joints along it every cycle and the
    model's errors turned that motion into tens of pixels (arm4, sim/turntable.toml seed
    1, fish-2: 2 to 50 px for 10 s, the alignment timed out); at 19 it aligned in 0.7 s.
    """
    return replace(
        align, law=cfg.moving_law or cfg.align_law, fine_enter_px=-1.0, tol_px=3.0,
        hold_frames=3, damping=max(align.damping, align.fine_damping),
    )  # fmt: skip


class TableKalmanLaw(KalmanLaw):
    """The Kalman law with its estimate judged significant as a whole: the feature velocity
    ``w`` (2N,) is fed forward by ``clip(z - 2, 0, 2) / 2``, ``z = ||w|| / (sigma sqrt(2N))``
    (on a still block ``||w||`` is about ``sigma sqrt(2N)``: z near 1, nothing fed).

    The registry's law weighs each coordinate on its own (none under 2 sigma, all over 4),
    which withholds the feed-forward of any coordinate moving at under 4 sigma (13 px/s at
    :data:`TABLE_KALMAN_ACCEL`): on a turntable the block's image velocity turns, each
    coordinate passes through those speeds, and its unfed part lags by ``(1/lambda)`` of it
    (arm4, 1 cm/s: a 1.3 px median lag where the proportional law's was 8.1 px, so 0.16 of
    it). A 1 cm/s block's whole velocity (about 60 px/s against ``sigma sqrt(8)``, 9 px/s)
    stands out at every angle.
    """

    @property
    def feedforward(self) -> F64 | None:
        f = self.filter
        if f is None:
            return None
        w = f.velocity
        z = float(np.linalg.norm(w)) / (f.velocity_sigma * math.sqrt(w.size))
        return w * (min(max(z - 2.0, 0.0), 2.0) / 2.0)


def tracking_law(aligner: Aligner) -> ServoLaw:
    """The aligner's law (``aligner.cfg.law``) built for a table's steady motion
    (:data:`TABLE_KALMAN_ACCEL`; the Kalman law as :class:`TableKalmanLaw`), on the same
    joints, limits and gain as its own."""
    c = aligner.cfg
    settings = LawSettings(
        gain=c.gain, interaction=c.interaction, square_side=aligner.side,
        kalman_accel=TABLE_KALMAN_ACCEL,
    )  # fmt: skip
    actuation = JointActuation(aligner.model, aligner.qdot_max, c.dt, c.damping)
    if c.law == KalmanLaw.name:
        return TableKalmanLaw(settings, actuation)
    return make_law(c.law, settings, actuation)


def derotated(px: np.ndarray, ref_px: np.ndarray) -> np.ndarray:
    """A square's corners (4 x 2 px) turned about their centroid to the rotation of
    ``ref_px`` (the angle that best maps one onto the other, 2-D Procrustes:
    ``atan2(sum(a x b), sum(a . b))`` over the centred corners a, b).

    Example:
        >>> sq = np.array([[1.0, 1], [-1, 1], [-1, -1], [1, -1]])
        >>> c, s = math.cos(0.2), math.sin(0.2)
        >>> ref = sq @ np.array([[c, -s], [s, c]]).T  # turned by 0.2 rad
        >>> bool(np.allclose(derotated(sq + 5, ref), ref + 5))
        True
    """
    c = px.mean(axis=0)
    a, b = px - c, ref_px - ref_px.mean(axis=0)
    th = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a * b)))
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    return c + a @ R.T


def follow_rotation(aligner: Aligner) -> None:
    """Make the aligner blind to the square's turn about the optical axis: each cycle's
    corners are turned to s*'s rotation before anything reads them.

    For an arm without a wrist roll on a turntable: it cannot turn the camera about its
    axis without moving it (the waist does both), so a block turning under it leaves an
    error the law cannot remove, and chasing it drags the camera off the block (arm4,
    sim/turntable.toml seed 1: 40 px and growing after 10 s). The grasp takes the block's
    turn from the close look (:func:`picker.task.grasp_step.look_closer_moving`)."""
    inner = aligner.measure

    def measure(px: np.ndarray) -> np.ndarray:
        px = px if inner is None else inner(px)
        loop = aligner._loop
        if loop is None or not np.all(np.isfinite(loop.desired.pixels_px)):
            return px
        return derotated(px, loop.desired.pixels_px)

    aligner.measure = measure


def predict_tool(motion: TableMotion | None, T: np.ndarray, dt: float) -> np.ndarray:
    """A tool pose over a block (``T_base_tool``, straight down), carried ``dt`` [s] on by
    the table: its position with the block's centre, its yaw turned as the block turns."""
    if motion is None or dt <= 0:
        return np.array(T, float)
    yaw = math.atan2(T[1, 0], T[0, 0])
    xy, yaw1 = motion.advance(T[:2, 3], yaw, dt)
    return tool_down(float(xy[0]), float(xy[1]), float(T[2, 3]), yaw1)


class TableClock:
    """Where the task's blocks are at a given time, from where and when each was seen.

    Args:
        motion: the table's motion (None: a still table; nothing here changes a position).
    """

    def __init__(self, motion: TableMotion | None) -> None:
        self.motion = motion
        self._t: dict[str, float] = {}  # block name -> when its report's xy was true

    @property
    def moving(self) -> bool:
        return self.motion is not None

    @property
    def turns(self) -> bool:
        """The table turns its blocks (a turntable)."""
        return self.motion is not None and self.motion.omega != 0.0

    def at(self, xy: np.ndarray, t0: float, t: float) -> np.ndarray:
        """A block seen at ``xy`` at time ``t0``, at time ``t`` (no queue at a belt's end)."""
        xy = np.asarray(xy, float)
        if self.motion is None:
            return xy.copy()
        return self.motion.advance(xy, 0.0, t - t0)[0]

    def sightings_at(
        self, sightings: list[Sighting], t: float, keep_yaw: bool = True
    ) -> list[Sighting]:
        """The sightings carried to time ``t`` (their yaws turned with a turntable).

        ``keep_yaw`` False on a turntable: the yaws left unknown, so that the plan does not
        turn a block away for its yaw now (a 4-joint arm's jaws), which the turn changes;
        the grasp waits for it to come round (:func:`picker.task.grasp_step.jaw_window`).
        """
        if self.motion is None:
            return sightings
        out = []
        for s in sightings:
            xy, yaw = self.motion.advance(s.xy, s.yaw or 0.0, t - s.t)
            known = s.yaw is not None and (keep_yaw or not self.turns)
            out.append(replace(s, xy=xy, yaw=wrap_quarter(yaw) if known else None, t=t))
        return out

    def refresh(self, blocks: list[BlockReport], t: float) -> None:
        """Carry the reported blocks still on the table (not placed) to time ``t``; a block
        not stamped yet is taken as seen at ``t``."""
        for b in blocks:
            t0 = self._t.get(b.name, t)
            if self.motion is not None and b.outcome != "placed":
                b.xy = tuple(float(v) for v in self.at(np.array(b.xy), t0, t))  # type: ignore[assignment]
            self._t[b.name] = t

    def seen(self, b: BlockReport, xy: np.ndarray, t: float) -> None:
        """The block was seen at ``xy`` at time ``t`` (from the aligned view, say)."""
        if self.motion is not None:
            b.xy = (float(xy[0]), float(xy[1]))
            self._t[b.name] = t

    def xy(self, b: BlockReport, t: float) -> np.ndarray:
        """Where the block is at time ``t``."""
        return self.at(np.array(b.xy), self._t.get(b.name, t), t)


def solve_on_arrival(
    mover: Mover,
    servo_map: ServoMap,
    now: float,
    where: Callable[[float], np.ndarray],
    height: float,
    q0: np.ndarray,
    moving: bool,
) -> np.ndarray:
    """Joint angles for the camera ``height`` [m] above where a block will be when the arm
    gets there: ``where(t)`` is its position at time ``t``; the arrival is estimated
    (:func:`move_time`) and the pose solved again for it, twice. Still: ``where(now)``.
    """
    q = mover.solve_camera_above(where(now), height, q0)
    for _ in range(2 if moving else 0):
        q = mover.solve_camera_above(where(now + move_time(servo_map, q0, q)), height, q0)
    return q


#: plan.py's reason for a queued block that a new survey did not see.
NOT_FOUND_AGAIN = "not found again when the table was surveyed"


def out_of_view(blocks: list[BlockReport], pending: set[int]) -> list[BlockReport]:
    """The blocks that were waiting (ids in ``pending``) and that the survey just failed
    for not seeing them, put back to be picked where the motion says they are.

    The survey's views cover the block region as drawn; a turntable carries blocks to the
    edge of its disc, out of those views, and the known motion still says where they are
    (an alignment that does not find one there re-surveys, at most ``align_retries`` times).
    """
    back = []
    for b in blocks:
        if id(b) in pending and b.outcome == "failed" and b.reason == NOT_FOUND_AGAIN:
            b.outcome, b.reason, b.failed_in = None, "", ""
            back.append(b)
    return back
