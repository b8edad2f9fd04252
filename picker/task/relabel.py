"""The close-range class check: seen from just above the aligned block, its class decides
the bin (the survey saw it from further away, often beside its neighbours)."""

from __future__ import annotations

from picker.task.bins import capacity, full_reason
from picker.task.config import BinPlace, Request, Table
from picker.task.plan import new_name
from picker.task.report import BlockReport, RunReport


def bin_full(bin_: BinPlace, side: float, filled: dict[str, int]) -> bool:
    """No slot left in ``bin_`` with ``filled`` (bin name -> blocks placed) so far.

    Example:
        >>> b = BinPlace("cat bin", "cat", (0.06, 0.2), (0.08, 0.08))  # 4 slots
        >>> bin_full(b, 0.03, {"cat bin": 3}), bin_full(b, 0.03, {"cat bin": 4})
        (False, True)
    """
    return filled.get(bin_.name, 0) >= capacity(bin_, side)


def confirm_class(
    b: BlockReport,
    seen: str | None,
    report: RunReport,
    request: Request,
    table: Table,
    filled: dict[str, int],
) -> tuple[str, str] | None:
    """Rename ``b`` to the class ``seen`` up close, or say why to give it up.

    Returns:
        None to go on (``b`` renamed, and the rename logged in ``report``, when ``seen``
        differs); else ``(outcome, reason)``: ``not_requested`` for a class nobody asked for,
        ``failed`` for a class whose bin is full (the plan left room for the blocks it
        thought were of that class, not for this one).
    """
    if seen is None or seen == b.label:
        return None
    if not request.wants(seen):
        return "not_requested", f"at close range it is a {seen}, which was not asked for"
    bin_ = table.bin(request.sort[seen])
    if bin_full(bin_, table.block_side, filled):
        return "failed", f"at close range it is a {seen}: {full_reason(bin_, table.block_side)}"
    old = b.name
    b.name, b.label, b.bin = new_name(report, seen), seen, bin_.name
    report.events.append(f"{old} is a {seen} at close range: now {b.name}")
    return None
