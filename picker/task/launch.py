"""What one ``picker run`` needs besides its rig (the request, the detector) and running
the task on a rig, with the run's exit code.

The rig is built by the caller (``picker.rigs``: sim, HIL or the real arm; one code path
for all three) after everything here has been checked, so that a bad request or detector
is found before a port opens; :func:`run_task` holds it in a ``with`` until the task ends.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from picker.errors import PickerError
from picker.interfaces import Rig, TruthSource, WorldSource
from picker.task import resume
from picker.task.config import Request, Table, TaskConfig, parse_sort
from picker.task.interrupts import EXIT_TERMINATED
from picker.task.machine import PickAndPlace, TaskListener
from picker.task.report import RunReport
from picker.task.resume import RunContext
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


def check_detector_classes(detector: BlockDetector, request: Request, name: str) -> None:
    """Refuse a detector that cannot name a requested class (before the rig opens).

    Without this a scene of the user's own blocks run with the shipped detector sees only
    the shipped classes: every block is not requested and the run "meets" a request of 0.

    Raises:
        PickerError: names the detector, the classes it lacks and those it knows.
    """
    known = detector.classes
    if not known:  # the simulator's truth names every class
        return
    wanted = [c for c in request.sort if request.only is None or c == request.only]
    missing = [c for c in wanted if c not in known]
    if missing:
        raise PickerError(
            f"detector {name} does not know {', '.join(missing)} (it knows "
            f"{', '.join(known)}): teach it the scene's blocks or pick another --detector"
        )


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
    report_path: str | Path | None = None,
    context: RunContext | None = None,
) -> RunResult:
    """Run the pick-and-place task on an open rig; the rig is closed afterwards (also when
    this raises), as its servo map's ``on_stop`` says.

    Args:
        detector: a detector, or its spec for :func:`load_detector`.
        report_path: where to keep the report (JSON, rewritten atomically after every
            block and at the end, with ``context`` and a simulated rig's world), so that
            :func:`resume_task` can continue the run however it ends; None: not written.
        context: the run's backend, scene, seed and arm, for a later resume to check.
    """
    return closed_after(
        rig,
        lambda: _run(rig, table, request, detector, cfg, listener, figures, report_path, context),
    )


def closed_after(rig: Rig, work: Callable[[], RunResult]) -> RunResult:
    """``work()`` on the open rig, then the rig closed (stopped as ``on_stop`` says), as
    ``with rig:`` does, except that a rig that cannot close after the task has reported
    does not lose the report: with the port lost, the stop cannot be sent, and that is
    added to the report (its reason, if it had none) and the exit code becomes FAULT's.
    """
    try:
        result = work()
    except BaseException as e:
        rig.__exit__(type(e), e, e.__traceback__)
        raise
    try:
        rig.close()
    except PickerError as e:
        rep = result.report
        rep.events.append(f"closing the rig failed: {e}")
        rep.reason = rep.reason or f"closing the rig failed: {e}"
        if result.exit_code in (EXIT_OK, EXIT_INCOMPLETE):
            result = RunResult(rep, EXIT_FAULT)
    return result


def resume_task(
    rig: Rig,
    table: Table,
    request: Request,
    report_path: str | Path,
    detector: str | BlockDetector = "blocks",
    *,
    cfg: TaskConfig | None = None,
    listener: TaskListener | None = None,
    figures: Path | None = None,
    context: RunContext | None = None,
    save_to: str | Path | None = None,
    restore_world: bool = True,
) -> RunResult:
    """Continue the run whose report is at ``report_path`` (see :mod:`picker.task.resume`).

    The blocks it placed are kept, checked in their bins by the camera, and not touched;
    the rest of the table is surveyed again and ``request`` carried out (``--count`` counts
    the earlier placed blocks too). The new report (the earlier placed blocks included) is
    kept at ``save_to`` (default: ``report_path``) as :func:`run_task` keeps it. The rig is
    closed afterwards, also when this raises.

    Args:
        rig: an open rig. A simulated one (sim or HIL) is a fresh world: with
            ``restore_world`` its blocks are first put where the report left them (False:
            the caller's world is already that table, e.g. the same process continues).
        context: this run's; the report's must match (backend, scene, seed, arm).

    Raises:
        ConfigError: the report cannot be read.
        PickerError: it was made by another run, or has no world for a simulated rig.
    """

    def work() -> RunResult:
        earlier = check_resume(report_path, context)
        if restore_world and isinstance(rig, WorldSource):
            if earlier.world is None:
                raise PickerError(
                    f"--resume {report_path}: the report holds no simulated world to continue"
                )
            resume.restore_world(rig.world, earlier.world, f"--resume {report_path}")
        return _run(
            rig, table, request, detector, cfg, listener, figures,
            report_path if save_to is None else save_to, context, earlier,
        )  # fmt: skip

    return closed_after(rig, work)


def check_resume(report_path: str | Path, context: RunContext | None) -> resume.EarlierRun:
    """The report read and checked against this run's context (before a rig opens)."""
    earlier = resume.load_run_report(report_path)
    resume.check_resumable(earlier, context)
    return earlier


def _run(
    rig: Rig,
    table: Table,
    request: Request,
    detector: str | BlockDetector,
    cfg: TaskConfig | None,
    listener: TaskListener | None,
    figures: Path | None,
    report_path: str | Path | None,
    context: RunContext | None,
    earlier: resume.EarlierRun | None = None,
) -> RunResult:
    det = load_detector(detector, rig) if isinstance(detector, str) else detector
    if figures is not None:
        figures.mkdir(parents=True, exist_ok=True)
    if earlier is None:
        task = PickAndPlace(rig, det, table, request, cfg, listener=listener, figures=figures)
    else:
        task = resume.ResumedPickAndPlace(
            rig, det, table, request, cfg, listener=listener, figures=figures,
            earlier=earlier.placed,
        )  # fmt: skip
        task.report.events.append(
            f"resumed from {earlier.path} ({len(earlier.placed)} block(s) placed before)"
        )
    if report_path is not None:
        writer = resume.ReportWriter(report_path, context, rig)
        writer.resumed_from = None if earlier is None else str(earlier.path)
        task.checkpoint = writer
    report = task.run()
    return RunResult(report, exit_code(report, task.interrupted, request, task.terminated))
