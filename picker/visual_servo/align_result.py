"""What the alignment loop is given (:class:`AlignConfig`), what it returns
(:class:`AlignResult` with a typed :class:`AlignOutcome`, or :class:`AlignError`) and what
it keeps between cycles (:class:`LoopState`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from picker.errors import PickerError
from picker.fiducials import Corners, CornerTracker
from picker.visual_servo.desired import DesiredFeatures
from picker.visual_servo.gains import AdaptiveGain, Gain
from picker.visual_servo.law_registry import LAW_NAMES, check_law_name

#: Servo-phase control laws the loop can run (the registry's; the fine phase is the same).
LAWS: tuple[str, ...] = LAW_NAMES


def fiducial_square_side(block_side: float, fiducial_side: float, inset: float) -> float:
    """Distance between adjacent fiducial centres on a block's top face [m].

    Example:
        >>> round(fiducial_square_side(0.030, 0.006, 0.0015), 4)
        0.021
    """
    return 2.0 * (block_side / 2 - inset - fiducial_side / 2)


@dataclass(frozen=True)
class AlignConfig:
    """Parameters of the alignment loop (SI units; pixels where named ``_px``).

    ``law`` picks the servo phase's law by its name in
    :mod:`~picker.visual_servo.law_registry`: ``"ibvs"`` (joint-space IBVS on the four
    points), ``"pbvs"`` (joint-space PBVS on ``(c*t_c, theta u)`` from the square's estimated
    pose), ``"pi"`` (IBVS plus an integral term) or ``"kalman"`` (IBVS plus the target's
    estimated feature motion), all in joint space.
    ``square_side`` is the block's fiducial square, the distance between adjacent fiducial
    centres [m]: required, from the caller's scene or table (:func:`fiducial_square_side`),
    never a default that would pretend to know the block.
    """

    height: float = 0.20  # camera above the block's top face at s* [m]
    min_height: float = 0.12  # ... or as high as reachable down to this
    yaw_free_height: float = 0.24  # start height for 4-joint arms (no wrist roll)
    dt: float = 1.0 / 30.0  # control period = camera frame period [s]
    # lambda 3-4 /s (it was 1.2-4: at ~1.5 /s far from s*, the servo phase took 1.5-2 s of
    # the 2.3-3.5 s median; 5 and above near s* set arm5 oscillating, 6 arm4 too)
    gain: Gain = field(
        default_factory=lambda: AdaptiveGain(lambda0=4.0, lambda_inf=3.0, slope0=40.0)
    )
    law: str = "ibvs"
    interaction: str = "mean"
    square_side: float = field(kw_only=True)
    tol_px: float = 0.5  # RMS feature error that counts as aligned
    hold_frames: int = 5  # ... for this many consecutive frames
    timeout_s: float = 10.0
    lost_frames_max: int = 5  # consecutive frames with a corner missing before giving up
    replan_px: float = 10.0  # 3.5 mm off at 0.2 m: close up already (at 4 px: 0.3-0.5 s more)
    qdot_fraction: float = 0.5  # of each joint's max velocity
    damping: float = 1e-3
    leash: float = 0.05  # max |q_cmd - q_measured| [rad]
    roi_margin_px: float = 30.0
    # below this (after the replan) the fine phase starts: one least-squares tick step from
    # 4 px lands within the model's few per cent (servoing from 4 to 1.5 px took 0.3-1 s)
    fine_enter_px: float = 4.0
    fine_exit_px: float = 8.0  # above this the fine phase gives way to servoing again
    fine_average: int = 4  # frames at rest averaged before each tick step
    fine_damping: float = 0.01
    # no tick step once the averaged error is within this [px], nor one whose predicted gain
    # is within fine_z standard errors of the average (picker.visual_servo.fine_phase);
    # z 0.5 against 1: same medians of time, arm5's final error 0.224 px against 0.25
    fine_goal_px: float = 0.25
    fine_z: float = 0.5
    # The tick floor: once floor_frames frames at rest have passed with no tick step worth
    # taking (fine_phase.fine_tick_step held), an averaged error within floor_tol_px is as
    # aligned as the arm can be. A 4-joint arm moves the image sideways with the waist
    # alone, 0.75-1.3 px a tick at 0.24 m, so half a tick plus the error across it can
    # stay over tol_px at the best pose it can take (bench align on arm4: 3 trials of 200
    # held there at 0.52-0.6 px until the 10 s timeout); 0.8 px is about half arm4's largest
    # tick step (0.65 px) plus the median error across it (0.18 px on seeds 0-19).
    floor_frames: int = 16
    floor_tol_px: float = 0.8
    # For an arm without wrist roll, the fine phase takes from the image the part of s*
    # that no joint motion can change (desired.with_shape_the_arm_can_show): s* is drawn
    # through the controller's models from the pose its IK found with the rotation left
    # free, and where the models are off no pose of 4 joints shows that shape (bench align
    # on arm4, seeds 0-44: a median 0.115 px of the final error was of that part). Not for
    # arm5, even on its yaw-free plans (a block near the base): there the step measured
    # worse: 0.247 px median on seeds 0-19 against 0.224 without it.
    shape_from_image: bool = True
    # Centroids corrected for the lens's distortion bias (picker.fiducials) in the loop's
    # tracking: off. (Acquisition always corrects: picker.fiducials.find_squares.)
    # Near the image centre, where s* lies, the bias is under 0.05 px; with it on, bench
    # align measured 99.5 % (arm4) and 98.5 % (arm5, 3 of 200 seeds ending 0.50-0.58 px)
    # against 99.5 % and 100 % off: the fine phase at the tick-grid floor re-rolls its
    # borderline seeds. The survey (picker.task.locate) corrects, where blocks sit anywhere.
    undistort_centroids: bool = False

    def __post_init__(self) -> None:
        check_law_name(self.law, "AlignConfig.law")


#: The reason an alignment ended at the tick floor starts so (bench align counts them).
FLOOR_REASON = "at the tick floor"


class AlignError(PickerError):
    """Alignment could not start: no complete fiducial square in view."""


class AlignOutcome(Enum):
    """How an alignment ended."""

    ALIGNED = "aligned"  #: RMS error within tol_px for hold_frames frames, or at the tick floor
    LOST = "lost"  #: a corner stayed missing for more than lost_frames_max frames
    TIMEOUT = "timeout"  #: not aligned within timeout_s
    UNREACHABLE = "unreachable"  #: no reachable camera pose shows the block as s* needs
    LEFT_IMAGE = "left_image"  #: a corner left the camera model's domain


@dataclass
class AlignStep:
    t: float
    features_px: np.ndarray  # 4 x 2 measured (nan rows where lost)
    error_rms_px: float
    q: np.ndarray
    q_dot: np.ndarray
    phase: str = ""  # the loop's phase (picker.visual_servo.fine_phase.PHASES); "" outside it


@dataclass
class AlignResult:
    """One alignment: its outcome, the details, and every step.

    Attributes:
        outcome: how it ended.
        reason: the details, for people (``"corners [2] missing for 6 frames"``).
        s_star_px: 4 x 2 desired pixels at the end (nan when nothing was planned).
        s_star_modelled_px: 4 x 2 s* before the fine phase took the shape the arm can show
            from the image (:func:`~picker.visual_servo.desired.with_shape_the_arm_can_show`);
            ``s_star_px`` when it never did.
        steps: one per control cycle.
        corner_identity: the acquisition corners (4 x 2), for bookkeeping.
    """

    outcome: AlignOutcome
    reason: str
    s_star_px: np.ndarray
    steps: list[AlignStep]
    t_start: float
    t_end: float
    corner_identity: np.ndarray | None = None
    s_star_modelled_px: np.ndarray | None = None

    @property
    def converged(self) -> bool:
        return self.outcome is AlignOutcome.ALIGNED

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start

    @property
    def final_error_px(self) -> float:
        return self.steps[-1].error_rms_px if self.steps else math.inf


@dataclass
class LoopState:
    """The state of one alignment between cycles (:class:`~picker.visual_servo.align.Aligner`)."""

    t0: float
    square: Corners
    tracker: CornerTracker
    desired: DesiredFeatures
    replanned: bool
    q_cmd: np.ndarray
    q_prev: np.ndarray
    steps: list[AlignStep] = field(default_factory=list)
    lost_run: int = 0
    held: int = 0
    fine: bool = False  # fine phase: the arm holds still, errors are averaged, tick steps
    rotation_matched: bool = False
    rest: list[np.ndarray] = field(default_factory=list)  # measurements since it stood still
    # every measurement at rest since the fine phase began, over all its stops: the estimate
    # of the part of the error no joint motion changes (desired.with_shape_the_arm_can_show)
    fine_rest: list[np.ndarray] = field(default_factory=list)
    # s* before the fine phase took its shape from the image (its rotation taken, for an arm
    # without wrist roll): what the models alone say the aligned square looks like
    modelled: DesiredFeatures | None = None
    floor: bool = False  # at rest floor_frames frames, and the fine phase took no tick step

    @property
    def phase(self) -> str:
        """The phase now (:data:`picker.visual_servo.fine_phase.PHASES`)."""
        return "fine" if self.fine else ("servo" if self.replanned else "coarse")

    def measured(self, meas: np.ndarray, still: bool) -> np.ndarray:
        """Take one frame's features (4 x 2 px); returns the estimate: the running mean of
        the frames at rest while the fine phase holds the arm ``still``, else ``meas``."""
        at_rest = self.fine and still
        self.rest = self.rest + [meas] if at_rest else [meas]
        if at_rest:
            self.fine_rest.append(meas)
        self.floor = self.floor and len(self.rest) > 1
        return np.mean(self.rest, axis=0)

    def leave_fine(self) -> None:
        """Knocked off the fine phase: its frames at rest go, and s* is the models' again
        (the next fine phase takes the rotation and the shape from its own frames)."""
        self.fine = False
        self.fine_rest = []
        if self.modelled is not None:
            self.desired, self.modelled = self.modelled, None

    def result(self, outcome: AlignOutcome, reason: str, t_end: float) -> AlignResult:
        """The alignment's result, ended at ``t_end`` [s]."""
        modelled = self.desired if self.modelled is None else self.modelled
        return AlignResult(
            outcome, reason, self.desired.pixels_px, self.steps, self.t0, t_end,
            self.square.corners_px, modelled.pixels_px,
        )  # fmt: skip
