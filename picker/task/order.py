"""The pick order: the sequence of blocks that minimises the arm's travel.

Seed 003 (appendix F) treats sorting as a small travelling-salesman problem. Each pick goes
from where the arm is to the block, then to the block's bin; the next pick starts at that
bin. The total travel of an order ``b_1 .. b_n`` from the start point ``s`` is::

    |s - p(b_1)| + sum_i |p(b_i) - bin(b_i)| + sum_{i<n} |bin(b_i) - p(b_{i+1})|

(distances in the table plane, m). The block-to-bin legs are the same for every order, so
the problem is a shortest Hamiltonian path over the "bin of the last block -> next block"
legs, solved exactly by Held-Karp dynamic programming (O(n^2 2^n): instant for a table of
blocks) up to :data:`MAX_EXACT` blocks. A crowded table has more: above that, nearest
neighbour from every first block, each improved by 2-opt and or-opt moves on the same travel
until none shortens it (a few per cent above the exact optimum at worst on random tables of
10-12 blocks; ``tests/test_order.py``). :func:`order_method` says which was used.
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
    start: Sequence[float] | np.ndarray,
    blocks: np.ndarray,
    bins: np.ndarray,
    count: int | None = None,
) -> tuple[list[int], float]:
    """The order of least total travel, and that travel [m].

    Args:
        start: (2,) where the arm starts, table plane [m].
        blocks: N x 2 block positions [m].
        bins: N x 2 the bin each block goes to [m].
        count: pick only this many: the ``count`` blocks (and their order) of least travel,
            block-to-bin legs included (they differ between blocks); None: all of them.

    Example:
        >>> blocks = np.array([[0.3, 0.0], [0.1, 0.0]]); bins = np.array([[0.3, 0.1], [0.1, 0.1]])
        >>> plan_order([0.0, 0.0], blocks, bins)[0]
        [1, 0]
    """
    blocks = np.asarray(blocks, float).reshape(-1, 2)
    bins = np.asarray(bins, float).reshape(-1, 2)
    n = len(blocks)
    m = n if count is None else max(0, min(int(count), n))
    if m == 0:
        return [], 0.0
    s = np.asarray(start, float)
    own = np.linalg.norm(bins - blocks, axis=1)  # block j to its bin
    first = np.linalg.norm(blocks - s, axis=1) + own
    leg = np.linalg.norm(bins[:, None, :] - blocks[None, :, :], axis=2) + own[None, :]
    order = held_karp(first, leg, m) if n <= MAX_EXACT else heuristic_order(first, leg, m)
    return order, travel(s, blocks, bins, order)


def held_karp(first: np.ndarray, leg: np.ndarray, m: int) -> list[int]:
    """The exact shortest path through ``m`` of the N blocks (dynamic programming over the
    subsets of at most ``m``: O(N^2 2^N)).

    Args:
        first: (N,) cost of taking block j first [m].
        leg: N x N cost of taking block j after block i [m].
    """
    n = len(first)
    full = 1 << n
    cost = np.full((full, n), math.inf)
    parent = np.full((full, n), -1, dtype=int)
    for j in range(n):
        cost[1 << j, j] = first[j]
    size = [bin(mask).count("1") for mask in range(full)]
    for mask in range(full):
        if size[mask] >= m:
            continue  # complete: not extended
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
    ends = [(cost[mask, j], mask, j) for mask in range(full) if size[mask] == m for j in range(n)]
    _, mask, j = min(ends)
    order = []
    while j >= 0:
        order.append(int(j))
        pj = parent[mask, j]
        mask &= ~(1 << j)
        j = int(pj)
    order.reverse()
    return order


def order_method(n: int) -> str:
    """How :func:`plan_order` orders ``n`` blocks (for the report)."""
    if n <= MAX_EXACT:
        return "exact (Held-Karp)"
    return "heuristic (nearest neighbour, then 2-opt and or-opt)"


def _path_cost(first: np.ndarray, leg: np.ndarray, order: list[int]) -> float:
    o = np.asarray(order)
    return float(first[o[0]] + leg[o[:-1], o[1:]].sum())


def _nearest_neighbour(first: np.ndarray, leg: np.ndarray, j: int, m: int) -> list[int]:
    order, left = [j], set(range(len(first))) - {j}
    while left and len(order) < m:
        j = min(left, key=lambda k: leg[order[-1], k])
        order.append(j)
        left.remove(j)
    return order


def _improve(first: np.ndarray, leg: np.ndarray, order: list[int]) -> list[int]:
    """2-opt (reverse a run) and or-opt (move a run of 1-3 elsewhere) until no move shortens
    the path. The legs are not symmetric (bin -> block), so every move is priced whole."""
    best, n = _path_cost(first, leg, order), len(order)
    better = True
    while better:
        better = False
        for i in range(n - 1):
            for k in range(i + 1, n):
                moves = [order[:i] + order[i : k + 1][::-1] + order[k + 1 :]]
                if k - i < 3:  # the run order[i..k], moved to every other gap
                    run, rest = order[i : k + 1], order[:i] + order[k + 1 :]
                    moves += [rest[:g] + run + rest[g:] for g in range(len(rest) + 1) if g != i]
                for m in moves:
                    c = _path_cost(first, leg, m)
                    if c < best - 1e-12:
                        best, order, better = c, m, True
    return order


def _swap_in(first: np.ndarray, leg: np.ndarray, order: list[int]) -> list[int]:
    """Of a partial order, replace a chosen block by one left out while that shortens it."""
    best = _path_cost(first, leg, order)
    better = True
    while better:
        better = False
        for out in set(range(len(first))) - set(order):
            for i in range(len(order)):
                o = order[:i] + [out] + order[i + 1 :]
                c = _path_cost(first, leg, o)
                if c < best - 1e-12:
                    best, order, better = c, _improve(first, leg, o), True
                    best = _path_cost(first, leg, order)
                    break
    return order


def heuristic_order(first: np.ndarray, leg: np.ndarray, m: int | None = None) -> list[int]:
    """A short order for many blocks: nearest neighbour from each first block, improved by
    :func:`_improve` (and, for ``m`` of them, by swapping blocks in); the shortest kept.

    Args:
        first: (N,) cost of taking block j first [m].
        leg: N x N cost of taking block j after block i [m].
        m: how many to take (default all).
    """
    n = len(first)
    m = n if m is None else m
    starts = sorted(range(n), key=lambda j: first[j])[: 8 if n <= 30 else 2]  # time bound
    tries = [_improve(first, leg, _nearest_neighbour(first, leg, j, m)) for j in starts]
    if m < n:
        tries = [_swap_in(first, leg, o) for o in tries]
    return min(tries, key=lambda o: _path_cost(first, leg, o))
