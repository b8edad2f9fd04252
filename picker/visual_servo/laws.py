"""Visual-servoing control laws: camera-twist IBVS, joint-space IBVS, PBVS, and saturation.

All laws impose an exponential decrease of the task error, ``e_dot = -lambda e``
(seed 001 eq. 2, seed 004 "basic kinematics controller"). Twists are (v, w), linear first,
in the camera frame [m/s, rad/s]; gains are :mod:`picker.visual_servo.gains` objects (or numbers).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from picker.arrays import F64
from picker.geometry import theta_u
from picker.visual_servo.gains import Gain, as_gain

__all__ = [
    "dls_pinv",
    "ibvs_twist",
    "joint_ibvs",
    "pbvs_twist",
    "saturate",
    "saturate_twist",
]


def saturate(v: ArrayLike, v_max: ArrayLike) -> F64:
    """Scale a whole velocity vector so no component exceeds its limit (ViSP's rule).

    When components exceed their limits, the vector is multiplied by the smallest
    ``|v_max_i| / |v_i|`` among them, so its direction is kept (``vpRobot::saturateVelocities``).

    Args:
        v: (n,) velocities.
        v_max: (n,) limits (their absolute values are used), or a scalar for all.

    Example:
        >>> saturate([0.1, -0.4, 0.3], 0.2)
        array([ 0.05, -0.2 ,  0.15])
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    v_max = np.abs(np.broadcast_to(np.asarray(v_max, dtype=np.float64), v.shape))
    over = np.abs(v) > v_max
    scale = float(np.min(v_max[over] / np.abs(v[over]))) if np.any(over) else 1.0
    return v * scale


def saturate_twist(v: ArrayLike, max_linear: float, max_angular: float) -> F64:
    """:func:`saturate` a twist (v, w) with one limit for the 3 linear [m/s] and one for the
    3 angular [rad/s] components, as ViSP's ``saturateVelocities`` does with such a v_max."""
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if v.shape != (6,):
        raise ValueError(f"a twist has 6 components (v, w), got {v.size}")
    return saturate(v, [max_linear] * 3 + [max_angular] * 3)


def ibvs_twist(L_hat: ArrayLike, e: ArrayLike, gain: Gain | float) -> F64:
    """Camera-twist IBVS: ``v = -lambda L_hat^+ (s - s*)``.

    Args:
        L_hat: 2N x 6 interaction-matrix estimate
            (:func:`~picker.visual_servo.interaction.estimate_interaction`).
        e: (2N,) error ``s - s*`` in normalized coordinates.
        gain: lambda [1/s], evaluated at ``||L_hat^+ e||_inf``.

    Returns:
        (6,) camera twist (v, w) in the camera frame [m/s, rad/s].
    """
    L_hat = np.asarray(L_hat, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64).reshape(-1)
    if L_hat.ndim != 2 or L_hat.shape != (e.size, 6):
        raise ValueError(f"L_hat must be {e.size} x 6 for {e.size} features, got {L_hat.shape}")
    e1 = np.linalg.pinv(L_hat) @ e
    return -as_gain(gain)(float(np.max(np.abs(e1)))) * e1


def pbvs_twist(T_cstar_c: ArrayLike, gain: Gain | float) -> F64:
    """PBVS on ``s = (c*t_c, theta u)``, ``s* = 0``: translation and rotation decouple.

    The scheme of Chaumette & Hutchinson, "Visual servo control, Part I" (IEEE RAM 2006),
    Sec. "Position-based visual servo control", second choice of features (seed 004: PBVS with
    ``s = (c*t_c, theta u)``, ``L = [[c*R_c, 0], [0, L_w]]``). With ``L_w theta u = theta u``
    the law is::

        v = -lambda c*R_c^T c*t_c,   w = -lambda theta u

    where ``theta u`` is the rotation vector of ``c*R_c``. The camera centre moves on a
    straight line towards the desired one (in continuous time) while it rotates about a
    fixed axis, both errors decreasing as ``exp(-lambda t)``.

    Args:
        T_cstar_c: 4x4 pose of the current camera in the desired camera frame
            (``T_cstar_object @ inv(T_c_object)`` from pose estimates).
        gain: lambda [1/s], evaluated at the infinity norm of ``(c*R_c^T c*t_c, theta u)``
            (the task in velocity space, as for IBVS).

    Returns:
        (6,) camera twist (v, w) in the current camera frame [m/s, rad/s].
    """
    T = np.asarray(T_cstar_c, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_cstar_c must be 4x4, got {T.shape}")
    R, t = T[:3, :3], T[:3, 3]
    e1 = np.concatenate([R.T @ t, theta_u(R)])
    return -as_gain(gain)(float(np.max(np.abs(e1)))) * e1


def dls_pinv(J: ArrayLike, damping: float) -> F64:
    """Damped least-squares inverse ``(J^T J + mu^2 I)^-1 J^T`` (n x m for an m x n J).

    With mu > 0 it is defined at singularities; its fixed points (``J^T e = 0``) are those of
    the plain least squares, so a law built on it still settles at the least-squares optimum.
    """
    J = np.asarray(J, dtype=np.float64)
    n = J.shape[1]
    return np.linalg.solve(J.T @ J + damping**2 * np.eye(n), J.T)


def joint_ibvs(
    L_hat: ArrayLike,
    e: ArrayLike,
    eJe: ArrayLike,
    cVe: ArrayLike,
    gain: Gain | float,
    *,
    q: ArrayLike,
    dt: float,
    lower: ArrayLike,
    upper: ArrayLike,
    qdot_max: ArrayLike,
    damping: float = 1e-3,
) -> F64:
    """Joint-space IBVS: ``q_dot = -lambda (L_hat cV_e eJ_e(q))^+ (s - s*)``, with limits.

    The feature Jacobian ``J = L_hat cV_e eJ_e`` (2N x n) is inverted by damped least squares
    (:func:`dls_pinv`), so an arm with fewer joints than the camera motion needs (the 4-joint
    arm has no wrist roll) settles at the least-squares optimum of ``||s - s*||`` instead of
    oscillating around an unreachable s*.

    Joint limits: no joint is driven past its limit in this step, ``q + q_dot dt`` stays in
    ``[lower, upper]`` (a joint already outside may only move back). A joint whose solution
    would cross its bound is fixed at the bound and the others are solved again for the rest
    of the task (its column leaves J), worst joint first. Then the whole vector is scaled so
    no ``|q_dot_i|`` exceeds ``qdot_max_i`` (:func:`saturate`), which keeps its direction and
    keeps it inside the position bounds.

    Args:
        L_hat: 2N x 6 interaction-matrix estimate.
        e: (2N,) error ``s - s*`` (normalized coordinates).
        eJe: 6 x n Jacobian of the effector frame e, twist in e's axes (``ArmModel.jacobian(q,
            frame, "local")``).
        cVe: 6x6 twist transform from e to the camera (``twist_transform(T_camera_e)``); the
            identity when e is the camera frame itself.
        gain: lambda [1/s], evaluated at ``||J^+ e||_inf`` [rad] (ViSP: the task in joint space).
        q: (n,) joint positions [rad].
        dt: control period [s], for the position limits.
        lower, upper: (n,) joint position limits [rad].
        qdot_max: (n,) joint velocity limits [rad/s].
        damping: DLS damping mu (adds mu^2 I to ``J^T J``).

    Returns:
        (n,) joint velocities [rad/s].
    """
    e = np.asarray(e, dtype=np.float64).reshape(-1)
    J = np.asarray(L_hat, dtype=np.float64) @ np.asarray(cVe, dtype=np.float64)
    J = J @ np.asarray(eJe, dtype=np.float64)
    n = J.shape[1]
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    lower = np.asarray(lower, dtype=np.float64).reshape(-1)
    upper = np.asarray(upper, dtype=np.float64).reshape(-1)
    if J.shape[0] != e.size or q.shape != (n,) or lower.shape != (n,) or upper.shape != (n,):
        raise ValueError(
            f"shapes disagree: J {J.shape}, e {e.shape}, q {q.shape}, limits {lower.shape}"
        )
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")

    e1 = dls_pinv(J, damping) @ e
    lam = as_gain(gain)(float(np.max(np.abs(e1))))
    s_dot = -lam * e  # the feature velocity the law asks for
    # Bounds on this step's velocity from the position limits; 0 is always inside, so a joint
    # outside its range is not pushed further out, only allowed back.
    lo = np.minimum((lower - q) / dt, 0.0)
    hi = np.maximum((upper - q) / dt, 0.0)

    q_dot = -lam * e1
    free = np.ones(n, dtype=bool)
    for _ in range(n):
        over = np.where(free, np.maximum(q_dot - hi, lo - q_dot), 0.0)
        if not np.any(over > 0):
            break
        worst = int(np.argmax(over))
        q_dot[worst] = np.clip(q_dot[worst], lo[worst], hi[worst])
        free[worst] = False
        if np.any(free):
            rest = s_dot - J[:, ~free] @ q_dot[~free]
            q_dot[free] = dls_pinv(J[:, free], damping) @ rest
    return saturate(q_dot, qdot_max)
