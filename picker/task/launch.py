"""What one ``picker run`` needs besides its rig (the request, the detector) and running
the task on a rig, with the run's exit code.

The rig is built by the caller (``picker.rigs``: sim, HIL or the real arm; one code path
for all three) after everything here has been checked, so that a bad request or detector
is found before a port opens; :func:`run_task` holds it in a ``with`` until the task ends.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from picker.errors import PickerError
from picker.interfaces import Rig, TruthSource
from picker.task.config import Request, Table, TaskConfig, parse_sort
from picker.task.interrupts import EXIT_TERMINATED
from picker.task.machine import PickAndPlace, TaskListener
from picker.task.report import RunReport
from picker.task.runner import BlockDetector

#: Exit codes of ``picker run``.
EXIT_OK, EXIT_INCOMPLETE, EXIT_FAULT, EXIT_INTERRUPTED = 0, 1, 3, 130


@dataclass
class RunResult:
    report: RunReport
    exit_code: int


def make_request(table: Table, sort: str | None, only: str | None, count: int | None) -> Request:
    """The user's request, checked against the table's classes and bins."""
    bins = {b.name: b.label for b in table.bins}
    if only is not None and only not in table.classes:
        raise PickerError(f"--only: unknown class {only!r}; classes are {', '.join(table.classes)}")
    if count is not None and count < 1:
        raise PickerError(f"--count must be at least 1, got {count}")
    return Request(parse_sort(sort, table.classes, bins), only, count, table.classes)


def load_detector(spec: str, rig: Rig | None = None) -> BlockDetector:
    """``truth`` (the simulator's ground truth, sim rigs only: needs the rig) or a model
    folder (loaded without a rig, so that a bad one is found before the rig opens)."""
    if spec == "truth":
        from picker.rigs.truth_detector import TruthDetector

        if rig is None or not isinstance(rig.camera, TruthSource):
            raise PickerError("--detector truth needs a simulated camera (--sim or --hil)")
        return TruthDetector(rig.camera)
    from picker.detection.detector import Detector

    return Detector.load(spec)


def exit_code(
    report: RunReport, interrupted: bool, request: Request | None = None, terminated: bool = False
) -> int:
    """``picker run``'s exit code: 0 when the request is met.

    Met: every requested block placed (``not_requested`` ones do not count), or, with
    ``--count N``, N blocks placed. Interrupted: 130 (Ctrl-C), 143 (SIGTERM).
    """
    if interrupted:
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
    if report.state == "FAULT":
        return EXIT_FAULT
    if request is not None and request.count is not None and report.placed >= request.count:
        return EXIT_OK
    if report.reason or any(b.outcome != "placed" for b in report.requested):
        return EXIT_INCOMPLETE
    return EXIT_OK


def run_task(
    rig: Rig,
    table: Table,
    request: Request,
    detector: str | BlockDetector = "blocks",
    *,
    cfg: TaskConfig | None = None,
    listener: TaskListener | None = None,
    figures: Path | None = None,
) -> RunResult:
    """Run the pick-and-place task on an open rig; the rig is closed afterwards (also when
    this raises), as its servo map's ``on_stop`` says.

    Args:
        detector: a detector, or its spec for :func:`load_detector`.
    """
    with rig:
        det = load_detector(detector, rig) if isinstance(detector, str) else detector
        if figures is not None:
            figures.mkdir(parents=True, exist_ok=True)
        task = PickAndPlace(rig, det, table, request, cfg, listener=listener, figures=figures)
        report = task.run()
    return RunResult(report, exit_code(report, task.interrupted, request, task.terminated))
