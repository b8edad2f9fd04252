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
the grid points within a tick of the least-squares step) is sent; repeat. While the arm
stands still the feature estimate is the running mean of the frames since it stopped (a
static scene makes them repeated measurements), which is also what the stopping rule reads.
An error over ``fine_exit_px`` returns to servoing. Alignment ends when ``hold_frames``
consecutive frames are within ``tol_px``, in either phase.

s* is planned from the square's estimated pose when the block is acquired, and planned
once more when the error first falls under ``replan_px``: the estimate from close up and
nearly overhead is better than from the survey pose.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from picker.camera import CameraModel
from picker.errors import PickerError, UnreachableError
from picker.fiducials import Corners, CornerTracker, FiducialConfig, extract_blobs, group_squares
from picker.interfaces import Arm, Camera, Clock, Frame
from picker.kinematics import ArmModel
from picker.visual_servo.depth import square_depths, square_pose
from picker.visual_servo.desired import DesiredFeatures, desired_features, with_rotation_of
from picker.visual_servo.features import normalized_from_pixels, stack
from picker.visual_servo.gains import AdaptiveGain, Gain
from picker.visual_servo.interaction import estimate_interaction
from picker.visual_servo.laws import dls_pinv, joint_ibvs


class AlignError(PickerError):
    """Alignment could not start: no complete fiducial square in view."""


@dataclass(frozen=True)
class AlignConfig:
    """Parameters of the alignment loop (SI units; pixels where named ``_px``)."""

    height: float = 0.20  # camera above the block's top face at s* [m]
    min_height: float = 0.12  # ... or as high as reachable down to this
    yaw_free_height: float = 0.24  # start height for 4-joint arms (no wrist roll)
    dt: float = 1.0 / 30.0  # control period = camera frame period [s]
    gain: Gain = field(
        default_factory=lambda: AdaptiveGain(lambda0=4.0, lambda_inf=1.2, slope0=40.0)
    )
    interaction: str = "mean"
    tol_px: float = 0.5  # RMS feature error that counts as aligned
    hold_frames: int = 5  # ... for this many consecutive frames
    timeout_s: float = 10.0
    lost_frames_max: int = 5  # consecutive frames with a corner missing before giving up
    replan_px: float = 4.0
    pixel_noise_px: float = 0.0  # added to measured centroids (benchmarks: sensor realism)
    qdot_fraction: float = 0.5  # of each joint's max velocity
    damping: float = 1e-3
    leash: float = 0.05  # max |q_cmd - q_measured| [rad]
    roi_margin_px: float = 30.0
    fine_enter_px: float = 1.5  # below this (after the replan) the fine phase starts
    fine_exit_px: float = 3.0  # above this the fine phase gives way to servoing again
    fine_average: int = 4  # frames at rest averaged before each tick step
    fine_damping: float = 0.01


@dataclass
class AlignStep:
    t: float
    features_px: np.ndarray  # 4 x 2 measured (nan rows where lost)
    error_rms_px: float
    q: np.ndarray
    q_dot: np.ndarray


@dataclass
class AlignResult:
    converged: bool
    reason: str
    s_star_px: np.ndarray
    steps: list[AlignStep]
    t_start: float
    t_end: float
    corner_identity: np.ndarray | None = None  # acquisition corners (4 x 2), for bookkeeping

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start

    @property
    def final_error_px(self) -> float:
        return self.steps[-1].error_rms_px if self.steps else math.inf


def fiducial_square_side(block_side: float, fiducial_side: float, inset: float) -> float:
    """Distance between adjacent fiducial centres on a block's top face [m]."""
    return 2.0 * (block_side / 2 - inset - fiducial_side / 2)


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


class Aligner:
    """Servo one block's fiducials to s* with joint-space IBVS.

    Args:
        arm: the arm to command (simulated, HIL or real).
        camera: its wrist camera.
        clock: the loop's clock (the sim clock in simulation).
        model: the controller's kinematic model (its belief of the camera mount).
        camera_model: the controller's camera model (its belief of the intrinsics).
        fiducials: fiducial extraction thresholds.
        square_side: distance between adjacent fiducial centres [m].
        max_velocity: (n,) joint velocity limits [rad/s] (from the servo map).
        config: loop parameters.
        on_frame: called with every frame (e.g. to log it, or to read ground truth).
        tick_rad: (n,) encoder tick of each joint [rad] (default 4096 per turn).
    """

    def __init__(
        self,
        arm: Arm,
        camera: Camera,
        clock: Clock,
        model: ArmModel,
        camera_model: CameraModel,
        fiducials: FiducialConfig,
        square_side: float,
        max_velocity: np.ndarray,
        config: AlignConfig | None = None,
        *,
        rng: np.random.Generator | None = None,
        on_frame: Callable[[Frame], None] | None = None,
        tick_rad: np.ndarray | None = None,
    ) -> None:
        self.arm, self.camera, self.clock = arm, camera, clock
        self.model, self.camera_model = model, camera_model
        self.fcfg = fiducials
        self.side = square_side
        self.cfg = config or AlignConfig()
        self.qdot_max = self.cfg.qdot_fraction * np.asarray(max_velocity, float)
        self.rng = rng or np.random.default_rng(0)
        self.on_frame = on_frame
        self.cycle_s: list[float] = []  # wall time of each full control cycle (no render/sleep)
        self.tick = (
            np.full(model.nq, 2 * math.pi / 4096) if tick_rad is None else np.asarray(tick_rad)
        )

    def _read(self) -> Frame:
        frame = self.camera.read()
        if self.on_frame is not None:
            self.on_frame(frame)
        return frame

    def acquire(
        self, frame: Frame, choose: Callable[[list[Corners]], Corners] | None = None
    ) -> Corners:
        """The block to align on: the complete square nearest the image centre (or ``choose``)."""
        squares = group_squares(extract_blobs(frame.image, self.fcfg), self.fcfg)
        if not squares:
            raise AlignError("no complete fiducial square (4 red corners) in view")
        if choose is not None:
            return choose(squares)
        c = np.array([self.camera_model.cx, self.camera_model.cy])
        return min(squares, key=lambda s: float(np.linalg.norm(s.corners_px.mean(axis=0) - c)))

    def _plan(self, xy: np.ndarray, q: np.ndarray) -> DesiredFeatures:
        T_c_sq = square_pose(xy, self.side)
        c = self.cfg
        # Four joints (waist + three pitch) cannot turn the camera about its optical axis
        # without moving it: the waist does both. A wrist roll can; a full pose that is
        # missed only through the controller's model errors does not make the arm yaw-free.
        rolls = self.model.nq >= 5
        return desired_features(
            self.model, self.camera_model, q, T_c_sq, self.side, c.height, c.min_height,
            c.height if rolls else c.yaw_free_height, try_full=rolls,
        )  # fmt: skip

    def _same_ticks(self, a: np.ndarray, b: np.ndarray) -> bool:
        return bool(np.all(np.abs(a - b) < 0.25 * self.tick))

    def _best_ticks(self, J: np.ndarray, e: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The joint goal on the encoder-tick grid that best cancels the error ``e``.

        The continuous least-squares step lands between ticks; of the 3^n tick-grid points
        within one tick of it, the one with the smallest predicted error
        ``||e + J (q_c - q)||`` wins. Combinations of joints turning opposite ways reach
        image motions much finer than one joint's tick, which the search finds.
        """
        dq = -dls_pinv(J, self.cfg.fine_damping) @ e
        target = np.clip(q + dq, self.model.lower, self.model.upper)
        centre = np.round(target / self.tick) * self.tick
        n = len(q)
        offsets = np.array(np.meshgrid(*[(-1, 0, 1)] * n, indexing="ij")).reshape(n, -1).T
        corners = np.clip(centre + offsets * self.tick, self.model.lower, self.model.upper)
        pred = e[None, :] + (corners - q) @ J.T
        return corners[int(np.argmin(np.sum(pred**2, axis=1)))]

    def taught(self, pixels_px: np.ndarray) -> DesiredFeatures:
        """s* taught by showing (``picker servo teach``): the pixels as they were seen."""
        xy = normalized_from_pixels(self.camera_model, pixels_px)
        Z = square_depths(xy, self.side)
        return DesiredFeatures(
            np.asarray(pixels_px, float), xy, Z, np.full(self.model.nq, np.nan), np.eye(4)
        )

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
        """
        cfg = self.cfg
        t0 = self.clock.now()
        frame = self._read()
        square = self.acquire(frame, choose)
        tracker = CornerTracker(self.fcfg, square.corners_px, square.area_px)
        q_meas = self.arm.read_positions()
        xy0 = normalized_from_pixels(self.camera_model, square.corners_px)
        try:
            desired = self._plan(xy0, q_meas) if desired_px is None else self.taught(desired_px)
        except UnreachableError as e:
            raise AlignError(f"no reachable desired pose above this block: {e}") from None
        replanned = desired_px is not None  # a taught s* is final
        q_cmd = q_meas.copy()
        steps: list[AlignStep] = []
        lost_run = held = 0
        fine = False  # fine phase: the arm holds still, errors are averaged, tick steps
        rotation_matched = False
        rest: list[np.ndarray] = []  # measurements since the arm last stood still
        q_prev = q_meas.copy()
        n = len(q_meas)

        def result(ok: bool, reason: str) -> AlignResult:
            return AlignResult(
                ok, reason, desired.pixels_px, steps, t0, self.clock.now(), square.corners_px
            )

        while self.clock.now() - t0 <= cfg.timeout_s:
            if steps:  # the acquisition frame is the first measurement
                frame = self._read()
            t_cycle = time.perf_counter()  # compute time per cycle, for `picker bench loop`
            pred = tracker.predicted_px
            m = cfg.roi_margin_px
            roi = (*(pred.min(axis=0) - m), *(pred.max(axis=0) + m))
            track = tracker.update(extract_blobs(frame.image, self.fcfg, roi))
            q_meas = self.arm.read_positions()
            if not track.ok:
                lost_run += 1
                held = 0
                steps.append(
                    AlignStep(self.clock.now(), track.corners_px, math.inf, q_meas, np.zeros(n))
                )
                if lost_run > cfg.lost_frames_max:
                    return result(
                        False, f"block lost: corners {track.lost} missing for {lost_run} frames"
                    )
                self.clock.sleep(cfg.dt)  # hold the last command and look again
                continue
            lost_run = 0
            meas = track.corners_px
            if cfg.pixel_noise_px > 0:
                meas = meas + self.rng.normal(0.0, cfg.pixel_noise_px, meas.shape)
            # While the arm stands still the scene is static, so frames are repeated
            # measurements of the same features: their running mean is the estimate.
            still = self._same_ticks(q_meas, q_prev) and self._same_ticks(q_meas, q_cmd)
            rest = rest + [meas] if (fine and still) else [meas]
            meas = np.mean(rest, axis=0)
            try:
                xy = normalized_from_pixels(self.camera_model, meas)
            except ValueError:
                return result(False, "a corner left the camera model's domain")
            err_px = _rms(meas, desired.pixels_px)
            if not replanned and err_px < cfg.replan_px:
                with contextlib.suppress(UnreachableError):  # else keep the first plan
                    desired = self._plan(xy, q_meas)
                if desired.yaw_free:
                    desired = with_rotation_of(desired, self.camera_model, meas)
                replanned = True
                err_px = _rms(meas, desired.pixels_px)
            held = held + 1 if (replanned and err_px <= cfg.tol_px) else 0
            if held >= cfg.hold_frames:
                steps.append(AlignStep(self.clock.now(), meas, err_px, q_meas, np.zeros(n)))
                return result(True, f"RMS error <= {cfg.tol_px} px for {held} frames")
            # One depth for all four corners: the square's per-corner depths differ by its
            # tilt, which noise in 20-px-apart corners makes unreliable, and a wrong depth
            # gradient sends the law along the arm's weakly observable tilt/shift direction.
            Z = np.full(4, float(np.mean(square_depths(xy, self.side))))
            L = estimate_interaction(cfg.interaction, xy, Z, desired.xy, desired.Z)
            e = stack(xy) - stack(desired.xy)
            eJe = self.model.jacobian(q_meas, "camera", "local")
            q_dot = np.zeros(n)
            if fine and err_px > cfg.fine_exit_px:
                fine = False  # knocked off: servo again from where the arm is
                q_cmd = q_meas.copy()
            elif not fine and replanned and err_px <= cfg.fine_enter_px:
                fine = True
                rotation_matched = False
                q_cmd = q_meas.copy()
                self.arm.command_positions(q_cmd)  # stop here
            if fine:
                if still and len(rest) >= cfg.fine_average and len(rest) % cfg.fine_average == 0:
                    if desired.yaw_free and not rotation_matched:
                        # at rest next to s*, the averaged image shows the final rotation best
                        desired = with_rotation_of(desired, self.camera_model, meas)
                        rotation_matched = True
                        e = stack(xy) - stack(desired.xy)
                    # e is from the averaged features already
                    q_next = self._best_ticks(L @ eJe, e, q_meas)
                    if not self._same_ticks(q_next, q_meas):
                        q_cmd = q_next
                        self.arm.command_positions(q_cmd)
            else:
                q_dot = joint_ibvs(
                    L, e, eJe, np.eye(6), cfg.gain, q=q_cmd, dt=cfg.dt, lower=self.model.lower,
                    upper=self.model.upper, qdot_max=self.qdot_max, damping=cfg.damping,
                )  # fmt: skip
                q_cmd = np.clip(q_cmd + q_dot * cfg.dt, q_meas - cfg.leash, q_meas + cfg.leash)
                q_cmd = np.clip(q_cmd, self.model.lower, self.model.upper)
                self.arm.command_positions(q_cmd)
            q_prev = q_meas
            self.cycle_s.append(time.perf_counter() - t_cycle)
            steps.append(AlignStep(self.clock.now(), meas, err_px, q_meas, q_dot))
            self.clock.sleep(cfg.dt)
        return result(False, f"not aligned within {cfg.timeout_s} s")
