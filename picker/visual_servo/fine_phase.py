"""The fine phase at the encoder-tick floor: whether to take a tick step, and the phases'
durations.

At the tick floor every step is a re-roll: the arm can only land on the tick grid, and the
step is chosen from the running mean of the frames at rest, whose noise is of the order
of the residual being cancelled. A step whose predicted gain is within the estimate's
noise buys nothing, and it costs a move plus a fresh average (6 frames or so). So a step is
taken only while the averaged error is over ``fine_goal_px`` *and* the best tick goal's
predicted improvement exceeds ``fine_z`` standard errors of that average::

    gain = err (1 - ||e + J dq|| / ||e||)  >  z sigma_hat / sqrt(n)

(``err`` the averaged RMS error [px], ``e`` the normalized error, ``J dq`` the tick step's
predicted feature change, ``sigma_hat`` the per-coordinate spread of the ``n`` frames at
rest [px]). Otherwise the arm holds and the average keeps improving, which lets the hold
complete when the error is within tolerance, or makes a real gain significant when not.
"""

from __future__ import annotations

import numpy as np

from picker.camera import CameraModel
from picker.kinematics import ArmModel
from picker.visual_servo.align_result import FLOOR_REASON, AlignConfig, AlignResult, LoopState
from picker.visual_servo.desired import with_rotation_of, with_shape_the_arm_can_show
from picker.visual_servo.features import rms_distance, stack
from picker.visual_servo.interaction import estimate_interaction
from picker.visual_servo.ticks import best_tick_goal, same_ticks

__all__ = [
    "PHASES", "at_tick_floor", "fine_goal", "fine_tick_step", "phase_durations", "rest_noise_px",
]  # fmt: skip

#: The alignment's phases, in the order they come: servoing on the first plan of s*
#: (``coarse``), servoing on the replanned s* (``servo``), tick steps at rest (``fine``).
PHASES: tuple[str, ...] = ("coarse", "servo", "fine")


def rest_noise_px(rest: list[np.ndarray]) -> float:
    """Standard error [px] of the mean of the frames at rest, ``sigma_hat / sqrt(n)``:
    ``sigma_hat`` the sample standard deviation (ddof 1) pooled over every coordinate;
    0 with fewer than two frames.

    Example:
        >>> a = np.zeros((4, 2))
        >>> round(rest_noise_px([a - 0.5, a + 0.5, a - 0.5, a + 0.5]), 4)  # sd 0.577, n 4
        0.2887
    """
    n = len(rest)
    if n < 2:
        return 0.0
    x = np.asarray(rest, float).reshape(n, -1)
    return float(np.sqrt(np.mean(np.var(x, axis=0, ddof=1))) / np.sqrt(n))


def fine_tick_step(
    J: np.ndarray,
    e: np.ndarray,
    err_px: float,
    q: np.ndarray,
    tick: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    damping: float,
    rest: list[np.ndarray],
    goal_px: float,
    z: float,
) -> np.ndarray | None:
    """The tick goal to send now, or None to hold still (module docstring).

    Args:
        J: m x n feature Jacobian (``L eJe``), normalized units per rad.
        e: (m,) normalized feature error of the averaged frames.
        err_px: the averaged RMS error [px].
        q: (n,) joint readings [rad].
        tick: (n,) encoder ticks [rad].
        limits: (lower, upper) joint limits [rad].
        damping: DLS damping of the least-squares step.
        rest: the frames averaged (each 4 x 2 px), for their noise.
        goal_px: no step once the averaged error is within this.
        z: standard errors the predicted gain must exceed.
    """
    if err_px <= goal_px:
        return None
    q_next = best_tick_goal(J, e, q, tick, limits[0], limits[1], damping)
    if same_ticks(q_next, q, tick):
        return None
    norm = float(np.linalg.norm(e))
    predicted = float(np.linalg.norm(e + J @ (q_next - q)))
    gain_px = err_px * (1.0 - predicted / norm) if norm > 0 else 0.0
    return q_next if gain_px > z * rest_noise_px(rest) else None


def fine_goal(
    lp: LoopState,
    cfg: AlignConfig,
    xy: np.ndarray,
    Z: np.ndarray,
    meas: np.ndarray,
    q: np.ndarray,
    model: ArmModel,
    camera: CameraModel,
    tick: np.ndarray,
) -> np.ndarray | None:
    """One decision of the fine phase at rest: the tick goal to send, or None to hold.

    ``xy``, ``Z`` and ``meas`` (px) are the averaged features, ``q`` the joint readings,
    ``model`` and ``camera`` the controller's models. A yaw-free s* first takes the
    rotation the averaged image shows (at rest next to s*, it shows the final one best),
    and (``cfg.shape_from_image``) the shape the arm can show, from every frame at rest
    since the fine phase began
    (:func:`~picker.visual_servo.desired.with_shape_the_arm_can_show`).
    """
    if lp.desired.yaw_free and not lp.rotation_matched:
        lp.desired = with_rotation_of(lp.desired, camera, meas)
        lp.rotation_matched = True
    d = lp.desired
    L = estimate_interaction(cfg.interaction, xy, Z, d.xy, d.Z)
    J = L @ model.jacobian(q, "camera", "local")
    if cfg.shape_from_image and d.yaw_free and not model.has_wrist_roll:
        if lp.modelled is None:
            lp.modelled = d
        d = lp.desired = with_shape_the_arm_can_show(lp.modelled, camera, J, lp.fine_rest)
    e = stack(xy) - stack(d.xy)
    err_px = rms_distance(meas, d.pixels_px)
    return fine_tick_step(
        J, e, err_px, q, tick, (model.lower, model.upper), cfg.fine_damping, lp.rest,
        cfg.fine_goal_px, cfg.fine_z,
    )  # fmt: skip


def at_tick_floor(lp: LoopState, cfg: AlignConfig, err_px: float) -> str:
    """Why the alignment ends at the tick floor, or "" while it does not: the arm has
    stood still ``cfg.floor_frames`` frames, the last decision held (no tick step worth
    taking: :func:`fine_tick_step`) and the averaged error ``err_px`` is within
    ``cfg.floor_tol_px``. The arm is then where the grid lets it be; waiting longer only
    refines the estimate of an error it cannot reduce."""
    if not (lp.floor and err_px <= cfg.floor_tol_px):
        return ""
    return (
        f"{FLOOR_REASON}: RMS error {err_px:.3f} px over {len(lp.rest)} frames at rest, "
        "no tick step predicted to reduce it"
    )


def phase_durations(result: AlignResult) -> dict[str, float]:
    """Time [s] the alignment spent in each of :data:`PHASES` (0 for one it never
    reached): each step's phase holds until the next step; the last step ends it."""
    out = dict.fromkeys(PHASES, 0.0)
    steps = result.steps
    ends = [s.t for s in steps[1:]] + [result.t_end]
    for s, t1 in zip(steps, ends, strict=True):
        if s.phase in out:
            out[s.phase] += max(0.0, t1 - s.t)
    return out
