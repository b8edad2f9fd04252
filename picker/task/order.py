"""The pick order: the sequence of blocks that minimises the arm's travel.

Seed 003 (appendix F) treats sorting as a small travelling-salesman problem. Each pick goes
from where the arm is to the block, then to the block's bin; the next pick starts at that
bin. The total travel of an order ``b_1 .. b_n`` from the start point ``s`` is::

    |s - p(b_1)| + sum_i |p(b_i) - bin(b_i)| + sum_{i<n} |bin(b_i) - p(b_{i+1})|

(distances in the table plane, m). The block-to-bin legs are the same for every order, so
the problem is a shortest Hamiltonian path over the "bin of the last block -> next block"
legs, solved exactly by Held-Karp dynamic programming (O(n^2 2^n): instant for a table of
blocks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

MAX_EXACT = 12


def travel(
    start: Sequence[float] | np.ndarray, blocks: np.ndarray, bins: np.ndarray, order: Sequence[int]
) -> float:
    """Total travel [m] of ``order`` (indices into ``blocks``/``bins``, N x 2 each)."""
    p = np.asarray(start, float)
    total = 0.0
    for i in order:
        total += float(np.linalg.norm(blocks[i] - p)) + float(np.linalg.norm(bins[i] - blocks[i]))
        p = bins[i]
    return total


def plan_order(
    start: Sequence[float] | np.ndarray, blocks: np.ndarray, bins: np.ndarray
) -> tuple[list[int], float]:
    """The order of least total travel, and that travel [m].

    Args:
        start: (2,) where the arm starts, table plane [m].
        blocks: N x 2 block positions [m].
        bins: N x 2 the bin each block goes to [m].

    Example:
        >>> blocks = np.array([[0.3, 0.0], [0.1, 0.0]]); bins = np.array([[0.3, 0.1], [0.1, 0.1]])
        >>> plan_order([0.0, 0.0], blocks, bins)[0]
        [1, 0]
    """
    blocks = np.asarray(blocks, float).reshape(-1, 2)
    bins = np.asarray(bins, float).reshape(-1, 2)
    n = len(blocks)
    if n == 0:
        return [], 0.0
    if n > MAX_EXACT:
        raise ValueError(f"{n} blocks: exact ordering is for at most {MAX_EXACT}")
    s = np.asarray(start, float)
    first = np.linalg.norm(blocks - s, axis=1)
    leg = np.linalg.norm(bins[:, None, :] - blocks[None, :, :], axis=2)  # bin(i) -> block(j)
    full = 1 << n
    cost = np.full((full, n), math.inf)
    parent = np.full((full, n), -1, dtype=int)
    for j in range(n):
        cost[1 << j, j] = first[j]
    for mask in range(full):
        for j in range(n):
            c = cost[mask, j]
            if not math.isfinite(c) or not mask & (1 << j):
                continue
            for k in range(n):
                if mask & (1 << k):
                    continue
                m2 = mask | (1 << k)
                v = c + leg[j, k]
                if v < cost[m2, k]:
                    cost[m2, k] = v
                    parent[m2, k] = j
    last = int(np.argmin(cost[full - 1]))
    order, mask = [], full - 1
    j = last
    while j >= 0:
        order.append(j)
        pj = parent[mask, j]
        mask &= ~(1 << j)
        j = int(pj)
    order.reverse()
    return order, travel(s, blocks, bins, order)
