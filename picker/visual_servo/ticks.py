"""The encoder-tick grid: where a Dynamixel can actually be sent (4096 ticks per turn)."""

from __future__ import annotations

import numpy as np

from picker.visual_servo.laws import dls_pinv


def same_ticks(a: np.ndarray, b: np.ndarray, tick: np.ndarray) -> bool:
    """Joint vectors ``a`` and ``b`` [rad] lie on the same ticks (within a quarter tick)."""
    return bool(np.all(np.abs(a - b) < 0.25 * tick))


def best_tick_goal(
    J: np.ndarray,
    e: np.ndarray,
    q: np.ndarray,
    tick: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    damping: float,
) -> np.ndarray:
    """The joint goal on the encoder-tick grid that best cancels the error ``e``.

    The continuous least-squares step ``dq = -J^+ e`` lands between ticks; of the 3^n
    tick-grid points within one tick of ``q + dq``, the one with the smallest predicted
    error ``||e + J (q_c - q)||`` wins. Combinations of joints turning opposite ways reach
    image motions much finer than one joint's tick, which the search finds.

    Args:
        J: m x n feature Jacobian (``L eJe``).
        e: (m,) feature error.
        q: (n,) joint angles now [rad].
        tick: (n,) each joint's tick [rad].
        lower, upper: (n,) joint limits [rad].
        damping: DLS damping of the least-squares step.

    Returns:
        (n,) joint goal [rad] on the grid, within the limits (a limit between two ticks:
        the tick inside it).

    Example:
        >>> tick = np.full(2, 0.01)
        >>> g = best_tick_goal(np.eye(2), np.array([-0.024, 0.0]), np.zeros(2), tick,
        ...                    -np.ones(2), np.ones(2), 1e-6)
        >>> np.round(g, 3).tolist()
        [0.02, 0.0]
    """
    dq = -dls_pinv(J, damping) @ e
    target = np.clip(q + dq, lower, upper)
    centre = np.round(target / tick) * tick
    n = len(q)
    offsets = np.array(np.meshgrid(*[(-1, 0, 1)] * n, indexing="ij")).reshape(n, -1).T
    # a limit between two ticks: its inner tick (a goal past it the servo never reaches,
    # and the fine phase would wait for it to arrive)
    lo, hi = np.ceil(lower / tick - 1e-9) * tick, np.floor(upper / tick + 1e-9) * tick
    corners = np.clip(centre + offsets * tick, lo, hi)
    pred = e[None, :] + (corners - q) @ J.T
    return corners[int(np.argmin(np.sum(pred**2, axis=1)))]
