"""The close-range class check (picker.task.relabel): rename, give up, or a full bin."""

from __future__ import annotations

import pytest

from picker.task.config import BinPlace, Request, Table
from picker.task.relabel import bin_full, confirm_class
from picker.task.report import BlockReport, RunReport

SIDE = 0.03
CAT = BinPlace("cat bin", "cat", (0.0, 0.17), (0.08, 0.08))  # 4 slots
BIRD = BinPlace("bird bin", "bird", (0.0, 0.265), (0.08, 0.08))
TABLE = Table(SIDE, 0.021, ("cat", "bird", "fish"), (CAT, BIRD))
ASKED = Request({"cat": "cat bin", "bird": "bird bin"})


def _bird() -> tuple[BlockReport, RunReport]:
    report = RunReport()
    b = BlockReport("bird-1", "bird", "bird bin", (0.2, 0.0))
    report.blocks.append(b)
    return b, report


class TestCorrectness:
    def test_the_same_class_or_none_seen_changes_nothing(self):
        b, report = _bird()
        assert confirm_class(b, "bird", report, ASKED, TABLE, {}) is None
        assert confirm_class(b, None, report, ASKED, TABLE, {}) is None
        assert (b.name, b.label, b.bin, report.events) == ("bird-1", "bird", "bird bin", [])

    def test_another_class_with_room_renames_the_block_and_its_bin(self):
        b, report = _bird()
        assert confirm_class(b, "cat", report, ASKED, TABLE, {"cat bin": 3}) is None
        assert (b.name, b.label, b.bin) == ("cat-1", "cat", "cat bin")
        assert report.events == ["bird-1 is a cat at close range: now cat-1"]

    def test_a_class_nobody_asked_for_is_not_requested(self):
        b, report = _bird()
        out = confirm_class(b, "fish", report, ASKED, TABLE, {})
        assert out == ("not_requested", "at close range it is a fish, which was not asked for")

    def test_a_class_whose_bin_is_full_gives_the_block_up(self):
        """Before: renamed into the full cat bin, the block met BinFullError in TRANSPORT
        while held (a FAULT)."""
        b, report = _bird()
        out = confirm_class(b, "cat", report, ASKED, TABLE, {"cat bin": 4})
        assert out == ("failed", "at close range it is a cat: cat bin is full (4 slots)")
        assert (b.name, b.bin) == ("bird-1", "bird bin")


class TestSelect:
    def test_a_queued_block_whose_slot_was_taken_fails_in_select(self):
        """A block renamed up close took the slot the plan kept for a queued block: that one
        is reported for a full bin before the arm moves, the next one is selected."""
        from picker.rigs.sim import make_rig
        from picker.rigs.truth_detector import TruthDetector
        from picker.task.machine import PickAndPlace
        from picker.task.states import Event

        rig = make_rig(None, 1)
        task = PickAndPlace(rig, TruthDetector(rig.camera), TABLE, ASKED)
        late = BlockReport("cat-2", "cat", "cat bin", (0.2, 0.05))
        bird = BlockReport("bird-1", "bird", "bird bin", (0.2, -0.05))
        task.report.blocks += [late, bird]
        task._queue = [late, bird]
        task._filled = {"cat bin": 4}
        assert task._select() is Event.NEXT
        assert task._current is bird
        assert (late.outcome, late.failed_in, late.reason) == (
            "failed", "SELECT", "cat bin is full (4 slots)"
        )  # fmt: skip


@pytest.mark.parametrize(
    ("filled", "full"),
    [({}, False), ({"cat bin": 3}, False), ({"cat bin": 4}, True), ({"bird bin": 9}, False)],
)
def test_bin_full_counts_only_its_own_bin(filled, full):
    assert bin_full(CAT, SIDE, filled) is full
