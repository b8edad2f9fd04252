"""Interaction matrices of point features, and the estimate ``L_hat`` a control law uses.

For a point with normalized coordinates (x, y) at depth Z, the motion of the camera with
twist ``v = (v, w)`` (camera frame, linear first) moves the feature as ``x_dot = L v`` with
(seeds 000, 001, 004; Chaumette & Hutchinson 2006)::

    L = [[-1/Z,    0, x/Z,   x*y, -(1+x^2),  y],
         [   0, -1/Z, y/Z, 1+y^2,     -x*y, -x]]

N points stack to a 2N x 6 matrix, rows in the order of ``s`` (x1, y1, x2, y2, ...).

The true L depends on the current features and depths, which a controller only estimates.
:func:`estimate_interaction` builds ``L_hat`` for the usual choices:

* ``current``: ``L(s, Z)`` at the current features (local minima possible, seed 004 ex. 1);
* ``desired``: ``L* = L(s*, Z*)``, constant (may fail for large rotations, seed 004 ex. 2/3);
* ``mean``: ``(L(s, Z) + L(s*, Z*)) / 2`` (Chaumette, seed 004; ViSP's ``vpServo::MEAN``);
* ``mean_pinv``: the matrix whose pseudo-inverse is ``(L(s, Z)^+ + L(s*, Z*)^+) / 2``, the
  mean of the pseudo-inverses of seed 003 eq. 5.9. Returning it as a matrix lets every law
  take one ``L_hat``: ``pinv(L_hat)`` gives back the mean of the pseudo-inverses.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from picker.arrays import F64

InteractionChoice = Literal["current", "desired", "mean", "mean_pinv"]
#: The accepted values of :data:`InteractionChoice`, for validation and help texts.
INTERACTION_CHOICES: tuple[str, ...] = get_args(InteractionChoice)

__all__ = [
    "INTERACTION_CHOICES",
    "InteractionChoice",
    "estimate_interaction",
    "interaction_matrix",
]


def interaction_matrix(xy: ArrayLike, Z: ArrayLike) -> F64:
    """Stacked interaction matrix of N normalized points.

    Args:
        xy: N x 2 normalized coordinates.
        Z: (N,) depths [m] (a scalar is used for every point); must be positive.

    Returns:
        2N x 6 matrix mapping the camera twist (v, w) [m/s, rad/s] to ``s_dot``.

    Example:
        >>> interaction_matrix([[0.5, 0.2]], 2.0)
        array([[-0.5 ,  0.  ,  0.25,  0.1 , -1.25,  0.2 ],
               [ 0.  , -0.5 ,  0.1 ,  1.04, -0.1 , -0.5 ]])
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must be N x 2, got shape {xy.shape}")
    n = xy.shape[0]
    Z = np.broadcast_to(np.asarray(Z, dtype=np.float64), (n,))
    if not np.all(Z > 0):
        raise ValueError(f"depths must be positive, got {Z.tolist()}")
    x, y = xy[:, 0], xy[:, 1]
    iz = 1.0 / Z
    L = np.zeros((n, 2, 6))
    L[:, 0] = np.column_stack([-iz, 0 * x, x * iz, x * y, -(1 + x * x), y])
    L[:, 1] = np.column_stack([0 * x, -iz, y * iz, 1 + y * y, -x * y, -x])
    return L.reshape(2 * n, 6)


def estimate_interaction(
    choice: InteractionChoice | str,
    xy: ArrayLike,
    Z: ArrayLike | None,
    xy_star: ArrayLike,
    Z_star: ArrayLike | None,
) -> F64:
    """The interaction-matrix estimate ``L_hat`` (2N x 6) for a control law.

    Args:
        choice: ``current``, ``desired``, ``mean`` or ``mean_pinv`` (module docstring).
        xy: N x 2 current normalized features.
        Z: (N,) depths used with the current features (true, estimated, Z* or a constant;
            see :mod:`picker.visual_servo.depth`); unused by ``desired``.
        xy_star: N x 2 desired normalized features.
        Z_star: (N,) desired depths; unused by ``current``.

    Raises:
        ValueError: unknown choice, or a depth the choice needs is None.
    """
    if choice not in INTERACTION_CHOICES:
        raise ValueError(f"unknown interaction choice {choice!r}; expected {INTERACTION_CHOICES}")
    if choice != "desired" and Z is None:
        raise ValueError(f"interaction {choice!r} needs the current depths Z")
    if choice != "current" and Z_star is None:
        raise ValueError(f"interaction {choice!r} needs the desired depths Z*")
    if choice == "current":
        assert Z is not None
        return interaction_matrix(xy, Z)
    assert Z_star is not None
    L_star = interaction_matrix(xy_star, Z_star)
    if choice == "desired":
        return L_star
    assert Z is not None
    L = interaction_matrix(xy, Z)
    if L.shape != L_star.shape:
        raise ValueError(f"{L.shape[0] // 2} current features but {L_star.shape[0] // 2} desired")
    if choice == "mean":
        return 0.5 * (L + L_star)
    return np.asarray(np.linalg.pinv(0.5 * (np.linalg.pinv(L) + np.linalg.pinv(L_star))), float)
