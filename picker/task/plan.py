"""From the survey's sightings to the blocks to pick, in the order of least travel.

Sightings are merged into blocks; blocks already in a bin are left alone; a block seen
again after a re-survey keeps its report (and its retry counts), one already placed, given
up or infeasible is not tried again, and one that was expected but not seen again is
reported. The feasible blocks are ordered by :func:`~picker.task.order.plan_order`.
"""

from __future__ import annotations

import math

import numpy as np

from picker.task.bins import capacity, full_reason
from picker.task.config import Request, Table
from picker.task.feasibility import check_block
from picker.task.locate import Sighting, merge
from picker.task.motion import Mover
from picker.task.order import MAX_EXACT, order_method, plan_order
from picker.task.report import BlockReport, RunReport


def new_name(report: RunReport, label: str) -> str:
    """``"cat-3"``: the next free name for a block of that class in the report."""
    n = sum(b.name.rsplit("-", 1)[0] == label for b in report.blocks) + 1
    return f"{label}-{n}"


def _same_block(report: RunReport, xy: np.ndarray, radius: float) -> BlockReport | None:
    """The report's block seen at ``xy`` on the table, if any. A placed block is in its bin,
    not where it stood: a block seen there is another one (e.g. dropped there by a fault)."""
    near = [
        (float(np.hypot(*(np.array(b.xy) - xy))), i)
        for i, b in enumerate(report.blocks)
        if b.outcome != "placed"
    ]
    near = [(d, i) for d, i in near if d < radius]
    return report.blocks[min(near)[1]] if near else None


def _note_unwanted(
    report: RunReport, unwanted: list[Sighting], request: Request, side: float
) -> None:
    """Blocks of a class outside ``--only`` go in the report as ``not_requested``."""
    for s in unwanted:
        if _same_block(report, s.xy, side) is None:
            b = BlockReport(new_name(report, s.label), s.label, request.sort.get(s.label, ""),
                            (float(s.xy[0]), float(s.xy[1])), "not_requested",
                            f"--only {request.only}")  # fmt: skip
            report.blocks.append(b)


def _within_capacity(
    report: RunReport, feasible: list[BlockReport], table: Table
) -> list[BlockReport]:
    """The blocks whose bins have room (the nearest to the bin kept); the rest reported.

    A bin holds :func:`~picker.task.bins.capacity` blocks; those placed already count.
    """
    keep = []
    for bin_ in table.bins:
        mine = [b for b in feasible if b.bin == bin_.name]
        placed = sum(b.outcome == "placed" and b.bin == bin_.name for b in report.blocks)
        room = max(0, capacity(bin_, table.block_side) - placed)
        mine.sort(key=lambda b: math.dist(b.xy, bin_.center))
        keep += mine[:room]
        for b in mine[room:]:
            b.outcome, b.reason, b.failed_in = (
                "failed",
                full_reason(bin_, table.block_side),
                "SELECT",
            )
    kept = {id(b) for b in keep}
    return [b for b in feasible if id(b) in kept]


def plan_blocks(
    report: RunReport,
    sightings: list[Sighting],
    table: Table,
    request: Request,
    mover: Mover,
    q0: np.ndarray,
    start_xy: np.ndarray,
    surveyed: str,
) -> list[BlockReport]:
    """The blocks to pick next, in order; updates ``report`` (new blocks, infeasible ones,
    the order and its travel, the reason when a requested class was not seen).

    Args:
        surveyed: how the survey went, for the message (``"after 3 survey poses"``).
    """
    side = table.block_side
    seen = [
        s
        for s in merge(sightings, side)
        if not any(b.contains(tuple(s.xy), side / 2) for b in table.bins)  # already sorted
    ]
    wanted = [s for s in seen if request.wants(s.label)]
    if request.only is not None and not wanted:
        report.reason = f"no {request.only} block in view {surveyed}"
    _note_unwanted(report, [s for s in seen if not request.wants(s.label)], request, side)
    placed_before = sum(b.outcome == "placed" for b in report.blocks)
    fresh: list[tuple[Sighting, BlockReport]] = []
    for s in wanted:
        prev = _same_block(report, s.xy, side)
        if prev is not None and prev.outcome not in (None, "not_requested"):
            continue  # placed, given up or infeasible: not tried again
        if prev is None:
            prev = BlockReport(
                new_name(report, s.label), s.label, request.sort[s.label], tuple(s.xy)
            )
            report.blocks.append(prev)
        elif prev.outcome == "not_requested":  # not wanted last time (--count, a label)
            if prev.label != s.label:
                prev.name, prev.label = new_name(report, s.label), s.label
            prev.bin, prev.outcome, prev.reason = request.sort[s.label], None, ""
        prev.xy = (float(s.xy[0]), float(s.xy[1]))
        fresh.append((s, prev))
    seen_again = {id(b) for _, b in fresh}
    for b in report.blocks:
        if b.outcome is None and id(b) not in seen_again:
            b.outcome, b.reason = "failed", "not found again when the table was surveyed"
            b.failed_in = "DETECT"
    feasible = []
    for s, b in fresh:
        f = check_block(mover, s.xy, s.yaw, side, np.array(table.bin(b.bin).center), q0)
        if f.ok:
            feasible.append(b)
        else:
            b.outcome, b.reason = "infeasible", f.reason
    feasible = _within_capacity(report, feasible, table)
    # --count k: the k blocks of least travel (and their order), not the first k seen
    count = None if request.count is None else max(0, request.count - placed_before)
    if not feasible:
        return []
    blocks = np.array([b.xy for b in feasible])
    bins = np.array([table.bin(b.bin).center for b in feasible])
    order, length = plan_order(start_xy, blocks, bins, count)
    for i in sorted(set(range(len(feasible))) - set(order)):
        feasible[i].outcome = "not_requested"
        feasible[i].reason = f"beyond --count {request.count} (farther to travel)"
    if not order:
        return []
    if len(feasible) > MAX_EXACT:
        report.events.append(f"pick order of {len(feasible)} blocks: {order_method(len(feasible))}")
    queue = [feasible[i] for i in order]
    report.order = [b.name for b in queue]
    report.travel_m = length
    return queue
