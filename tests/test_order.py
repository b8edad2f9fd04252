"""The pick order above the exact solver's limit (a crowded table)."""

from __future__ import annotations

import numpy as np
import pytest

from picker.task.order import MAX_EXACT, heuristic_order, order_method, plan_order, travel


def _table(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(-0.3, 0.3, (n, 2))


def test_twenty_blocks_are_ordered() -> None:
    """Above MAX_EXACT the order came from a traceback; now every block once, the travel
    that of the order, and no worse than the order seen."""
    blocks, bins = _table(np.random.default_rng(3), 20)
    order, length = plan_order([0.2, 0.0], blocks, bins)
    assert sorted(order) == list(range(20))
    assert length == pytest.approx(travel([0.2, 0.0], blocks, bins, order))
    assert length < travel([0.2, 0.0], blocks, bins, range(20))
    assert order_method(20).startswith("heuristic") and order_method(MAX_EXACT).startswith("exact")


def test_heuristic_within_a_few_percent_of_exact() -> None:
    rng = np.random.default_rng(11)
    ratios = []
    for _ in range(8):
        n = int(rng.integers(10, MAX_EXACT + 1))
        blocks, bins = _table(rng, n)
        start = np.array([0.2, 0.0])
        _, best = plan_order(start, blocks, bins)  # exact at n <= MAX_EXACT
        first = np.linalg.norm(blocks - start, axis=1)
        leg = np.linalg.norm(bins[:, None] - blocks[None], axis=2)
        h = heuristic_order(first, leg)
        assert sorted(h) == list(range(n))
        ratios.append(travel(start, blocks, bins, h) / best)
    assert min(ratios) >= 1.0 - 1e-12
    assert max(ratios) <= 1.03, ratios
    assert np.mean(ratios) <= 1.01, ratios


def test_plan_reports_the_heuristic(monkeypatch: pytest.MonkeyPatch) -> None:
    """A table of more blocks than MAX_EXACT is planned (not a traceback) and the report
    says how its order was found."""
    from picker.task import plan
    from picker.task.config import BinPlace, Request, Table
    from picker.task.feasibility import Feasibility
    from picker.task.locate import Sighting
    from picker.task.report import RunReport

    monkeypatch.setattr(plan, "check_block", lambda *a, **k: Feasibility(True))
    rng = np.random.default_rng(5)
    xy = [np.array([0.12 + 0.045 * (i % 4), -0.2 + 0.045 * (i // 4)]) for i in range(16)]
    rng.shuffle(xy)
    sightings = [Sighting("cat", 0.9, (0, 0, 1, 1), p, 0.0, True) for p in xy]
    table = Table(0.03, 0.02, ("cat",), (BinPlace("cat bin", "cat", (-0.1, 0.25), (0.3, 0.3)),))
    report = RunReport()
    queue = plan.plan_blocks(
        report, sightings, table, Request({"cat": "cat bin"}), None, None, np.zeros(2), "x"
    )
    assert len(queue) == 16 and report.travel_m > 0
    assert any("heuristic" in e for e in report.events), report.events


def test_count_takes_the_blocks_of_least_travel() -> None:
    """With ``count`` the chosen blocks are the ones of least travel (bin legs included),
    exact and heuristic alike: here the first block in the list is the far one."""
    blocks = np.array([[0.28, -0.2], [0.15, 0.05], [0.2, 0.2], [0.12, 0.1]])
    bins = np.array([[0.06, 0.2]] * 4)
    order, length = plan_order([0.2, 0.0], blocks, bins, count=1)
    best = min(range(4), key=lambda j: travel([0.2, 0.0], blocks, bins, [j]))
    assert order == [best] and best != 0
    order2, length2 = plan_order([0.2, 0.0], blocks, bins, count=2)
    pairs = [(a, b) for a in range(4) for b in range(4) if a != b]
    assert length2 == pytest.approx(min(travel([0.2, 0.0], blocks, bins, p) for p in pairs))
    rng = np.random.default_rng(2)
    big, big_bins = _table(rng, 16)
    o, _ = plan_order([0.2, 0.0], big, big_bins, count=3)  # heuristic (16 > MAX_EXACT)
    assert len(set(o)) == 3
    nearest = min(range(16), key=lambda j: travel([0.2, 0.0], big, big_bins, [j]))
    assert travel([0.2, 0.0], big, big_bins, o) <= travel([0.2, 0.0], big, big_bins, [0, 1, 2])
    assert plan_order([0.2, 0.0], big, big_bins, count=1)[0] == [nearest]


def test_plan_with_count_skips_the_far_first_seen_block(monkeypatch: pytest.MonkeyPatch) -> None:
    """``--count 1`` took the first block seen; now the one of least travel."""
    from picker.task import plan
    from picker.task.config import BinPlace, Request, Table
    from picker.task.feasibility import Feasibility
    from picker.task.locate import Sighting
    from picker.task.report import RunReport

    monkeypatch.setattr(plan, "check_block", lambda *a, **k: Feasibility(True))
    far, near = np.array([0.25, -0.08]), np.array([0.16, 0.07])
    sightings = [Sighting("cat", 0.9, (0, 0, 1, 1), p, 0.0, True) for p in (far, near)]
    table = Table(0.03, 0.02, ("cat",), (BinPlace("cat bin", "cat", (0.06, 0.2), (0.08, 0.08)),))
    report = RunReport()
    req = Request({"cat": "cat bin"}, count=1)
    queue = plan.plan_blocks(report, sightings, table, req, None, None, np.array([0.2, 0.0]), "x")
    assert [b.xy for b in queue] == [tuple(near)]
