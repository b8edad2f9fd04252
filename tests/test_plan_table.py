"""Planning the next blocks from a survey: which sightings are blocks the report knows."""

from __future__ import annotations

import numpy as np
import pytest

from picker.task import plan
from picker.task.config import BinPlace, Request, Table
from picker.task.feasibility import Feasibility
from picker.task.locate import Sighting
from picker.task.report import BlockReport, RunReport

SIDE = 0.03
CAT = BinPlace("cat bin", "cat", (0.0, 0.17), (0.12, 0.085))
BIRD = BinPlace("bird bin", "bird", (0.0, 0.265), (0.12, 0.085))


def _plan(report: RunReport, sightings: list[Sighting]) -> list[BlockReport]:
    table = Table(SIDE, 0.02, ("cat", "bird"), (CAT, BIRD))
    request = Request({"cat": "cat bin", "bird": "bird bin"})
    return plan.plan_blocks(report, sightings, table, request, None, None, np.zeros(2), "x")


@pytest.fixture(autouse=True)
def _all_feasible(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(plan, "check_block", lambda *a, **k: Feasibility(True))


def test_a_block_seen_where_a_placed_one_stood_is_a_new_block() -> None:
    """Regression (bench soak --hil, seed 42): a bird knocked out of the fingers by a servo
    alarm landed 2.4 cm from where a cat stood before it was placed; on resume the bird was
    taken for the placed cat and never picked (the run ended DONE, the bird on the table)."""
    report = RunReport()
    report.blocks.append(BlockReport("cat-1", "cat", "cat bin", (0.2261, 0.0458), "placed"))
    bird = Sighting("bird", 0.95, (0, 0, 1, 1), np.array([0.222, 0.022]), 0.1, True)
    queue = _plan(report, [bird])
    assert [(b.label, b.bin) for b in queue] == [("bird", "bird bin")]
    assert report.blocks[0].outcome == "placed" and report.blocks[0].name == "cat-1"


def test_a_block_given_up_is_still_known_where_it_lies() -> None:
    """A block that failed (on the table still) is not tried again when seen there."""
    report = RunReport()
    report.blocks.append(
        BlockReport("cat-1", "cat", "cat bin", (0.20, 0.0), "failed", reason="grasp missed 3x")
    )
    cat = Sighting("cat", 0.95, (0, 0, 1, 1), np.array([0.205, 0.004]), 0.0, True)
    assert _plan(report, [cat]) == []
    assert len(report.blocks) == 1
