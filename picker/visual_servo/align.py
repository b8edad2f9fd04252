"""Closed-loop alignment: servo the arm until the block's fiducials sit at s*.

One cycle, as in ARCHITECTURE.md::

    Camera.read() -> extract_blobs (ROI around the tracked square) -> CornerTracker
      -> normalize -> IPPE_SQUARE depths -> L_hat (mean of current and desired)
      -> q_dot = -lambda (L_hat eJ_e(q))^+ (s - s*) -> Arm.command_positions(q_cmd)

The controller works only from what a real one would have: the image, the joint readings,
and its *models* of the camera and the arm (which may be off from the truth: perturbed
intrinsics, a camera mount a few mm out). The joint command is integrated (``q_cmd +=
q_dot dt``, kept within a leash of the measured angles) so that velocities smaller than one
encoder tick per cycle still accumulate into tick steps instead of rounding away.

Joints move in encoder ticks (0.088 deg on an MX-28, about a pixel of image motion per
tick here), so near s* a velocity law only dithers between neighbouring ticks, and
measurement noise, amplified along the arm's weakly observable tilt/shift direction, makes
it wander. So the loop has two phases. *Servo*: the law above, until the error is under
``fine_enter_px``. *Fine*: the arm holds still; the error is averaged over
``fine_average`` frames at rest; the tick-grid goal with the smallest predicted error (of
the grid points within a tick of the least-squares step) is sent if the step is worth it
(:mod:`~picker.visual_servo.fine_phase`: error over ``fine_goal_px``, predicted gain over
``fine_z`` standard errors); repeat. While the arm stands still the feature estimate is the
running mean of the frames since it stopped (repeated measurements of a static scene),
which is also what the stopping rule reads. An error over ``fine_exit_px`` returns to
servoing. Alignment ends when ``hold_frames`` consecutive frames are within ``tol_px``, or
at the tick floor: ``floor_frames`` frames at rest with no tick step worth taking and the
averaged error within ``floor_tol_px`` (the best pose the arm can take is there).

s* is planned from the square's estimated pose when the block is acquired, and planned
once more when the error first falls under ``replan_px``: the estimate from close up and
nearly overhead is better than from the survey pose (for the fine phase's changes to it,
:func:`~picker.visual_servo.fine_phase.fine_goal`).

The servo phase runs any :class:`~picker.visual_servo.servo_law.ServoLaw` on the joints
(``AlignConfig.law`` names one in the registry, IBVS by default, or the caller passes one),
reset on every new s* and told the joint read-back velocity. The component is built one
way, from a rig (:meth:`Aligner.from_rig`), works on every backend, and paces itself by the
camera: a camera whose ``read()`` waits for the next frame (``paced``) sets the loop's
rhythm, a simulated one is read after sleeping ``dt`` on the clock. It never adds noise and
never times itself; benchmarks do that (``picker.bench``), through ``measure`` and by timing
:meth:`Aligner.step`.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from typing import Self

import numpy as np

from picker.camera import CameraModel
from picker.errors import UnreachableError
from picker.fiducials import (
    Corners,
    CornerTracker,
    FiducialConfig,
    extract_blobs,
    find_squares,
    load_config,
)
from picker.interfaces import Arm, Camera, Clock, Frame, Rig
from picker.kinematics import ArmModel
from picker.visual_servo.align_result import (
    AlignConfig,
    AlignError,
    AlignOutcome,
    AlignResult,
    AlignStep,
    LoopState,
    fiducial_square_side,
)
from picker.visual_servo.depth import square_depths, square_pose
from picker.visual_servo.desired import DesiredFeatures, desired_features, with_rotation_of
from picker.visual_servo.features import PointFeatures, normalized_from_pixels, rms_distance
from picker.visual_servo.fine_phase import at_tick_floor, fine_goal
from picker.visual_servo.law_registry import make_law
from picker.visual_servo.servo_law import JointActuation, LawSettings, ServoLaw
from picker.visual_servo.ticks import same_ticks

__all__ = [
    "AlignConfig",
    "AlignError",
    "AlignOutcome",
    "AlignResult",
    "AlignStep",
    "Aligner",
    "fiducial_square_side",
]


class Aligner:
    """Servo one block's fiducials to s* with joint-space visual servoing.

    Build it with :meth:`from_rig`. Args (the rig's parts):
        arm: the arm to command (simulated, HIL or real).
        camera: its wrist camera.
        clock: the loop's clock (the sim clock in simulation).
        model: the controller's kinematic model (its belief of the camera mount).
        camera_model: the controller's camera model (its belief of the intrinsics).
        max_velocity: (n,) joint velocity limits [rad/s] (from the servo map).
        tick_rad: (n,) encoder tick of each joint [rad] (from the servo map).
        config: loop parameters, with the block's fiducial square.
        fiducials: fiducial extraction thresholds (default ``calibration/fiducials.toml``).
        measure: maps each cycle's measured corners (4 x 2 px) to what the controller sees;
            the identity by default (benchmarks add sensor noise here).
        on_frame: called with every frame (e.g. to log it, or to read ground truth).
        law: the servo phase's law (default: ``config.law`` from the registry, on the joints).
    """

    def __init__(
        self,
        arm: Arm,
        camera: Camera,
        clock: Clock,
        model: ArmModel,
        camera_model: CameraModel,
        *,
        max_velocity: np.ndarray,
        tick_rad: np.ndarray,
        config: AlignConfig,
        fiducials: FiducialConfig | None = None,
        measure: Callable[[np.ndarray], np.ndarray] | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        law: ServoLaw | None = None,
    ) -> None:
        self.arm, self.camera, self.clock = arm, camera, clock
        self.model, self.camera_model = model, camera_model
        self.cfg = config
        self.fcfg = fiducials or load_config()
        self.side = self.cfg.square_side
        self.qdot_max = self.cfg.qdot_fraction * np.asarray(max_velocity, float)
        self.tick = np.asarray(tick_rad, float)
        self._centroid_camera = camera_model if self.cfg.undistort_centroids else None
        self.measure = measure
        self.on_frame = on_frame
        c = self.cfg
        self.law = law or make_law(
            c.law, LawSettings(gain=c.gain, interaction=c.interaction, square_side=self.side),
            JointActuation(model, self.qdot_max, c.dt, c.damping),
        )  # fmt: skip
        self._law_goal: DesiredFeatures | None = None  # the s* the law was reset on (if any)
        self._loop: LoopState | None = None

    @classmethod
    def from_rig(
        cls,
        rig: Rig,
        config: AlignConfig,
        *,
        fiducials: FiducialConfig | None = None,
        measure: Callable[[np.ndarray], np.ndarray] | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        camera: Camera | None = None,
    ) -> Self:
        """The aligner of a rig: its arm, camera (or ``camera``, e.g. the rig's camera
        behind a watchdog), clock, models and servo limits."""
        joints = rig.servo_map.joints
        return cls(
            rig.arm,
            camera or rig.camera,
            rig.clock,
            rig.model,
            rig.camera_model,
            max_velocity=np.array([j.max_velocity for j in joints]),
            tick_rad=np.array([j.tick_rad for j in joints]),
            config=config,
            fiducials=fiducials,
            measure=measure,
            on_frame=on_frame,
        )

    def _read(self) -> Frame:
        frame = self.camera.read()
        if self.on_frame is not None:
            self.on_frame(frame)
        return frame

    def acquire(
        self, frame: Frame, choose: Callable[[list[Corners]], Corners] | None = None
    ) -> Corners:
        """The block to align on: the complete square nearest the image centre (or ``choose``).

        Squares are found by :func:`~picker.fiducials.find_squares` (centroids corrected
        for the lens, as everywhere a square becomes a pose); the loop's tracking then
        measures under ``AlignConfig.undistort_centroids``.
        """
        squares = find_squares(frame.image, self.fcfg, self.camera_model)
        if not squares:
            raise AlignError("no complete fiducial square (4 red corners) in view")
        if choose is not None:
            return choose(squares)
        c = np.array([self.camera_model.cx, self.camera_model.cy])
        return min(squares, key=lambda s: float(np.linalg.norm(s.corners_px.mean(axis=0) - c)))

    def plan(self, xy: np.ndarray, q: np.ndarray) -> DesiredFeatures:
        """s* for the square seen at ``xy`` (4 x 2 normalized) with the arm at ``q``.

        Raises:
            UnreachableError: no reachable camera pose above the block.
        """
        T_c_sq = square_pose(xy, self.side)
        c = self.cfg
        # Four joints (waist + three pitch) cannot turn the camera about its optical axis
        # without moving it: the waist does both. A wrist roll can; a full pose that is
        # missed only through the controller's model errors does not make the arm yaw-free.
        rolls = self.model.has_wrist_roll
        return desired_features(
            self.model, self.camera_model, q, T_c_sq, self.side, c.height, c.min_height,
            c.height if rolls else c.yaw_free_height, try_full=rolls,
        )  # fmt: skip

    def taught(self, pixels_px: np.ndarray) -> DesiredFeatures:
        """s* taught by showing (``picker servo teach``): the pixels as they were seen."""
        xy = normalized_from_pixels(self.camera_model, pixels_px)
        Z = square_depths(xy, self.side)
        return DesiredFeatures(
            np.asarray(pixels_px, float), xy, Z, np.full(self.model.nq, np.nan), np.eye(4)
        )

    def _result(self, outcome: AlignOutcome, reason: str) -> AlignResult:
        assert self._loop is not None
        return self._loop.result(outcome, reason, self.clock.now())

    def start(
        self,
        frame: Frame,
        choose: Callable[[list[Corners]], Corners] | None = None,
        desired_px: np.ndarray | None = None,
    ) -> AlignResult | None:
        """Acquire a block in ``frame`` and plan s*; a result only if that already fails.

        Raises:
            AlignError: no complete fiducial square in view.
        """
        t0 = self.clock.now()
        square = self.acquire(frame, choose)
        q = self.arm.read_positions()
        xy0 = normalized_from_pixels(self.camera_model, square.corners_px)
        unreachable = None
        try:
            desired = self.plan(xy0, q) if desired_px is None else self.taught(desired_px)
        except UnreachableError as e:
            unreachable = f"no reachable desired pose above this block: {e}"
            nan = np.full((4, 2), np.nan)
            desired = DesiredFeatures(nan, nan, np.full(4, np.nan), q, np.eye(4))
        tracker = CornerTracker(self.fcfg, square.corners_px, square.area_px)
        # a taught s* is final
        self._loop = LoopState(t0, square, tracker, desired, desired_px is not None, q.copy(), q)
        if unreachable is not None:
            return self._result(AlignOutcome.UNREACHABLE, unreachable)
        return None

    def run(
        self,
        choose: Callable[[list[Corners]], Corners] | None = None,
        desired_px: np.ndarray | None = None,
    ) -> AlignResult:
        """Acquire a block and align on it; see the module docstring for the phases.

        Args:
            choose: picks the block among the complete squares in view (default: the one
                nearest the image centre).
            desired_px: a taught s* (4 x 2, :func:`picker.fiducials.order_corners` order);
                default: planned from the block's estimated pose and kept up to date.

        Raises:
            AlignError: no complete fiducial square in view at the start.
        """
        frame = self._read()
        early = self.start(frame, choose, desired_px)
        if early is not None:
            return early
        assert self._loop is not None
        first = True
        while self.clock.now() - self._loop.t0 <= self.cfg.timeout_s:
            if not first:  # the acquisition frame is the first measurement
                frame = self._read()
            first = False
            done = self.step(frame)
            if done is not None:
                return done
            if not self.camera.paced:  # a paced camera's read() waits for the next frame
                self.clock.sleep(self.cfg.dt)
        return self._result(AlignOutcome.TIMEOUT, f"not aligned within {self.cfg.timeout_s} s")

    def step(self, frame: Frame) -> AlignResult | None:
        """One control cycle on ``frame``: measure, update s*, command the arm.

        Returns:
            the result when the alignment has ended (aligned, lost, left the image), else
            None.
        """
        lp = self._loop
        if lp is None:
            raise RuntimeError("Aligner.step() before start()")
        cfg = self.cfg
        pred = lp.tracker.predicted_px
        m = cfg.roi_margin_px
        roi = (*(pred.min(axis=0) - m), *(pred.max(axis=0) + m))
        blobs = extract_blobs(frame.image, self.fcfg, roi, self._centroid_camera)
        track = lp.tracker.update(blobs)
        q_meas = self.arm.read_positions()
        if not track.ok:
            lp.lost_run += 1
            lp.held = 0
            self._record(lp, track.corners_px, math.inf, q_meas)
            if lp.lost_run > cfg.lost_frames_max:
                return self._result(
                    AlignOutcome.LOST, f"corners {track.lost} missing for {lp.lost_run} frames"
                )
            return None  # hold the last command and look again
        lp.lost_run = 0
        meas = track.corners_px if self.measure is None else self.measure(track.corners_px)
        # While the arm stands still the scene is static, so frames are repeated
        # measurements of the same features: their running mean is the estimate.
        still = same_ticks(q_meas, lp.q_prev, self.tick) and same_ticks(q_meas, lp.q_cmd, self.tick)
        meas = lp.measured(meas, still)
        try:
            xy = normalized_from_pixels(self.camera_model, meas)
        except ValueError:
            return self._result(AlignOutcome.LEFT_IMAGE, "a corner left the camera model's domain")
        err_px = rms_distance(meas, lp.desired.pixels_px)
        if not lp.replanned and err_px < cfg.replan_px:
            with contextlib.suppress(UnreachableError):  # else keep the first plan
                lp.desired = self.plan(xy, q_meas)
            if lp.desired.yaw_free:
                lp.desired = with_rotation_of(lp.desired, self.camera_model, meas)
            lp.replanned = True
            err_px = rms_distance(meas, lp.desired.pixels_px)
        lp.held = lp.held + 1 if (lp.replanned and err_px <= cfg.tol_px) else 0
        if lp.held >= cfg.hold_frames:
            done = f"RMS error <= {cfg.tol_px} px for {lp.held} frames"
        else:
            done = at_tick_floor(lp, cfg, err_px)
        if done:
            self._record(lp, meas, err_px, q_meas)
            return self._result(AlignOutcome.ALIGNED, done)
        q_dot = self._command(lp, xy, meas, err_px, q_meas, still)
        lp.q_prev = q_meas
        self._record(lp, meas, err_px, q_meas, q_dot)
        return None

    def _record(self, lp: LoopState, px: np.ndarray, err_px: float, q: np.ndarray,
                q_dot: np.ndarray | None = None) -> None:  # fmt: skip
        """One step in the result, with the loop's phase (``q_dot`` None: zeros)."""
        q_dot = np.zeros(len(q)) if q_dot is None else q_dot
        lp.steps.append(AlignStep(self.clock.now(), px, err_px, q, q_dot, lp.phase))

    def _command(
        self,
        lp: LoopState,
        xy: np.ndarray,
        meas: np.ndarray,
        err_px: float,
        q_meas: np.ndarray,
        still: bool,
    ) -> np.ndarray:
        """The phase logic and the arm command of one cycle; returns the servo's q_dot."""
        cfg = self.cfg
        # One depth for all four corners: the square's per-corner depths differ by its
        # tilt, which noise in 20-px-apart corners makes unreliable, and a wrong depth
        # gradient sends the law along the arm's weakly observable tilt/shift direction.
        Z = np.full(4, float(np.mean(square_depths(xy, self.side))))
        q_dot = np.zeros(len(q_meas))
        if lp.fine and err_px > cfg.fine_exit_px:
            lp.leave_fine()  # knocked off: servo again from where the arm is
            lp.q_cmd = q_meas.copy()
            self._law_goal = None  # with the law reset: its state predates the fine phase
        elif not lp.fine and lp.replanned and err_px <= cfg.fine_enter_px:
            lp.fine = True
            lp.rotation_matched = False
            lp.q_cmd = q_meas.copy()
            self.arm.command_positions(lp.q_cmd)  # stop here
        if lp.fine:
            if still and len(lp.rest) >= cfg.fine_average and len(lp.rest) % cfg.fine_average == 0:
                q_next = fine_goal(lp, cfg, xy, Z, meas, q_meas, self.model, self.camera_model,
                                   self.tick)  # fmt: skip
                if q_next is not None:
                    lp.q_cmd = q_next
                    self.arm.command_positions(lp.q_cmd)
                lp.floor = q_next is None and len(lp.rest) >= cfg.floor_frames
            return q_dot
        if lp.desired is not self._law_goal:  # planned, replanned, turned or knocked off
            self.law.reset(PointFeatures(lp.desired.xy, lp.desired.Z))
            self._law_goal = lp.desired
        q_read = (q_meas - lp.q_prev) / cfg.dt  # the joint read-back velocity
        q_dot = self.law.command(PointFeatures(xy, Z), q_meas, q_read, q_cmd=lp.q_cmd)
        q_cmd = np.clip(lp.q_cmd + q_dot * cfg.dt, q_meas - cfg.leash, q_meas + cfg.leash)
        lp.q_cmd = np.clip(q_cmd, self.model.lower, self.model.upper)
        self.arm.command_positions(lp.q_cmd)
        return q_dot
