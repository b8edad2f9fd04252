"""Bins fill: slots planned from the bin's size and the block's side, a full bin reported,
never a block put on another."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from picker.task import plan
from picker.task.bins import BinFullError, bin_slots, capacity, slot, slot_span
from picker.task.config import BinPlace, Request, Table
from picker.task.feasibility import Feasibility
from picker.task.locate import Sighting
from picker.task.report import BlockReport, RunReport
from picker.task.targeting import bin_slot

SIDE = 0.03
CAT = BinPlace("cat bin", "cat", (0.06, 0.2), (0.08, 0.08))


@pytest.mark.parametrize(("size", "n"), [((0.08, 0.08), 4), ((0.12, 0.08), 6), ((0.03, 0.03), 1),
                                         ((0.2, 0.16), 20), ((0.02, 0.1), 0)])  # fmt: skip
def test_slots_fit_the_bin_and_never_overlap(size: tuple[float, float], n: int) -> None:
    b = BinPlace("b", "cat", (0.0, 0.25), size)
    slots = bin_slots(b, SIDE)
    assert len(slots) == n == capacity(b, SIDE)
    e = slot_span(SIDE)
    for p, q in itertools.combinations(slots, 2):  # room for two turned blocks side by side
        assert max(abs(p[0] - q[0]), abs(p[1] - q[1])) >= e - 1e-9
    for p in slots:  # a turned block's footprint inside the bin, when it fits at all
        for i in range(2):
            assert abs(p[i] - b.center[i]) + min(e, size[i]) / 2 <= size[i] / 2 + 1e-9


def test_the_fifth_block_has_no_slot() -> None:
    """Before: the fifth block into a 4-slot bin went to the first block's slot."""
    taken = [bin_slot(CAT, SIDE, k) for k in range(4)]
    assert len(set(taken)) == 4
    with pytest.raises(BinFullError, match=r"cat bin is full \(4 slots\)"):
        bin_slot(CAT, SIDE, 4)
    small = BinPlace("cat bin", "cat", (0.06, 0.2), (0.08, 0.08), capacity=2)
    assert capacity(small, SIDE) == 2
    with pytest.raises(BinFullError, match=r"\(2 slots\)"):
        slot(small, SIDE, 2)


def test_plan_reports_blocks_for_a_full_bin(monkeypatch: pytest.MonkeyPatch) -> None:
    """Six cat blocks, a bin with 4 slots and one placed already: three are planned, the
    three farthest from the bin reported failed with the bin's name and slot count."""
    monkeypatch.setattr(plan, "check_block", lambda *a, **k: Feasibility(True))
    xy = [np.array([0.14 + 0.04 * i, -0.1 + 0.03 * i]) for i in range(6)]
    sightings = [Sighting("cat", 0.9, (0, 0, 1, 1), p, 0.0, True) for p in xy]
    table = Table(SIDE, 0.02, ("cat",), (CAT,))
    report = RunReport()
    done = BlockReport("cat-0", "cat", "cat bin", (0.0, 0.0), outcome="placed")
    report.blocks.append(done)
    queue = plan.plan_blocks(
        report, sightings, table, Request({"cat": "cat bin"}), None, None, np.zeros(2), "x"
    )
    assert len(queue) == 3
    full = [b for b in report.blocks if b.outcome == "failed"]
    assert [b.reason for b in full] == ["cat bin is full (4 slots)"] * 3
    d = lambda b: math.dist(b.xy, CAT.center)  # noqa: E731
    assert max(d(b) for b in queue) <= min(d(b) for b in full)


def test_blocks_are_set_down_square_to_the_bin() -> None:
    """arm5 kept the grasp's yaw (a block at 40 deg spans 0.042 m, more than a slot); the
    place yaw is the quarter turn of the jaws nearest them, square to the bin."""
    from picker.task.bins import place_yaw

    for jaw, want in ((0.3, 0.0), (1.2, math.pi / 2), (-2.0, -math.pi / 2), (3.0, math.pi)):
        assert place_yaw(jaw) == pytest.approx(want)
