"""The pick-and-place state machine: one code path for the sim, HIL and real rigs.

It runs from the table in :mod:`picker.task.states`: each state's handler does its work and
returns an :class:`~picker.task.states.Event`; the next state is looked up, never coded in
the handler. Every transition is logged (a JSON line on the ``picker.task`` logger, and a
rerun event when recording) with its reason. Any fault — a servo alarm or bus error, a
motion timeout, a frozen camera, a command that would leave the limits or touch the table,
Ctrl-C — sends the machine to FAULT, which stops the arm where it is.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from picker.errors import UnreachableError
from picker.fiducials import load_config
from picker.interfaces import Frame, Rig
from picker.task.alignment import near_enough, save_figure, task_align_config
from picker.task.bins import full_reason, place_yaw
from picker.task.config import Request, Table, TaskConfig
from picker.task.feasibility import tool_yaw
from picker.task.grasp_step import grasp
from picker.task.grasping import settle_gripper, still_held, vertical_to
from picker.task.locate import Sighting, locate
from picker.task.motion import Mover, UnsafeCommandError, tool_down
from picker.task.moving import (
    TableClock,
    follow_rotation,
    out_of_view,
    solve_on_arrival,
    tracking_config,
    tracking_law,
)
from picker.task.plan import plan_blocks
from picker.task.relabel import bin_full, confirm_class
from picker.task.report import BlockReport, RunReport
from picker.task.runner import BlockDetector, StateMachine, TaskListener
from picker.task.states import Event, State
from picker.task.survey import survey_again, survey_poses
from picker.task.targeting import bin_slot, choose_near, grasp_pose, label_at
from picker.task.watchdog import FreshFrames
from picker.visual_servo.align import Aligner, AlignError, AlignOutcome, AlignResult

E = Event


class PickAndPlace(StateMachine):
    """Sort the requested blocks on the table into their bins.

    Args:
        rig: the backend (sim, HIL, real): arm, camera, clock and the controller's models.
        detector: finds and labels blocks in a frame (the Faster R-CNN).
        table: block geometry and bins.
        request: which classes go where, ``--only``, ``--count``.
        cfg: motion, checks and retry limits.
        listener: told of transitions, frames and alignments (rerun recording).
        figures: folder for one PNG per alignment (feature trajectories, error), or None.
        measure: passed to each alignment's :class:`~picker.visual_servo.align.Aligner`.
    """

    #: On a moving table, time the grasp from the table's motion (off: grasp where the
    #: block was last seen, as on a still table; for showing what the prediction does).
    predict_grasp = True

    def __init__(
        self,
        rig: Rig,
        detector: BlockDetector,
        table: Table,
        request: Request,
        cfg: TaskConfig | None = None,
        *,
        listener: TaskListener | None = None,
        figures: Path | None = None,
        measure: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.rig, self.detector, self.table, self.request = rig, detector, table, request
        self.cfg = cfg or TaskConfig()
        self.listener = listener
        self.figures = figures
        self.measure = measure  # benchmarks add centroid noise here (Aligner.measure)
        self.fiducials = load_config()
        self.camera = FreshFrames(rig.camera, rig.clock, self.cfg.frame_timeout_s)
        self.mover = Mover(rig, self.cfg, self._held_depth)
        self.table_clock = TableClock(table.motion)  # where blocks are when (a moving table)
        self.report = RunReport()
        self.interrupted = False
        self._state = State.INIT
        self._why = ""
        self._fault_reason = ""
        self._current: BlockReport | None = None
        self._handlers: dict[State, Callable[[], Event]] = {
            State.INIT: self._init, State.HOME: self._home, State.SURVEY: self._survey,
            State.DETECT: self._detect, State.SELECT: self._select,
            State.APPROACH: self._approach, State.ALIGN: self._align, State.GRASP: self._grasp,
            State.LIFT: self._lift, State.TRANSPORT: self._transport, State.PLACE: self._place,
            State.RELEASE: self._release, State.RETREAT: self._retreat, State.DONE: self._done,
            State.FAULT: self._fault,
        }  # fmt: skip
        self._pose_i = 0
        self._survey_qs: list[np.ndarray] | None = None
        self._sightings: list[Sighting] = []
        self._queue: list[BlockReport] = []
        self._aligned: AlignResult | None = None
        self._grasp_fails: dict[str, int] = {}
        self._last_frame: Frame | None = None
        self._filled: dict[str, int] = {}  # blocks placed per bin
        self._holding = False
        self._looks_again = 0  # surveys after the queue ran out
        self._placed_at_plan = 0  # blocks placed when the last survey was planned

    def _read(self) -> Frame:
        frame = self.camera.read()
        if self.listener is not None:
            self.listener.frame(frame, self.rig)
        return frame

    def _held_depth(self) -> float:
        return self.table.block_side / 2 if self._holding else 0.0

    def _q(self) -> np.ndarray:
        return self.rig.arm.read_positions()

    # -- states -------------------------------------------------------------------------------

    def _init(self) -> Event:
        self.rig.arm.enable()  # safe start: holds where it is
        self.rig.arm.set_gripper(self.rig.servo_map.gripper.max_opening)
        return E.OK

    def _home(self) -> Event:
        self.mover.move(self.rig.q_home, "home")
        self._pose_i = 0
        self._sightings = []
        return E.OK

    def _survey_pose(self, i: int) -> np.ndarray:
        if self._survey_qs is None:  # the waist turns, or views that cover the table
            self._survey_qs = survey_poses(
                self.rig.model, self.rig.camera_model, self.rig.q_home, self.cfg.survey_yaws,
                self.table.survey_cover, self.table.block_side,
            )  # fmt: skip
        return self._survey_qs[i]

    def _survey(self) -> Event:
        self.mover.move(self._survey_pose(self._pose_i), f"survey pose {self._pose_i + 1}")
        return E.OK

    def _detect(self) -> Event:
        frame = self._read()
        dets = [d for d in self.detector.detect(frame) if d.score >= self.cfg.detect_min_score]
        if self.listener is not None:
            self.listener.detections(frame, dets)
        t = self.table
        self._sightings += locate(
            dets, frame.image, self._q(), self.rig.model, self.rig.camera_model,
            self.fiducials, t.square_side, t.block_side, frame.t,
        )  # fmt: skip
        self._pose_i += 1
        self._why = f"{len(dets)} blocks found in survey view {self._pose_i}"
        if self._pose_i < len(self._survey_qs or ()):
            return E.MORE
        self._plan()
        self._why += f"; {len(self._queue)} to pick"
        return E.SURVEYED

    def _plan(self) -> None:
        self._placed_at_plan = self.report.placed
        q0, now = self._q(), self.rig.clock.now()
        n = len(self._survey_qs or ())
        self.table_clock.refresh(self.report.blocks, now)  # all at one time, the survey's too
        pending = {id(b) for b in self.report.blocks if b.outcome is None}
        self._queue = plan_blocks(
            self.report,
            self.table_clock.sightings_at(self._sightings, now, self.rig.model.has_wrist_roll),
            self.table,
            self.request, self.mover, q0, self.rig.model.fk(q0, "tool")[:2, 3],
            f"after {n} survey poses",
        )  # fmt: skip
        self.table_clock.refresh(self.report.blocks, now)
        if self.table_clock.moving and self.request.count is None:  # carried out of view
            self._queue += out_of_view(self.report.blocks, pending)

    def _select(self) -> Event:
        self._current = None
        self._holding = False
        while self._queue:
            b = self._queue.pop(0)
            if b.outcome is not None:
                continue
            bin_ = self.table.bin(b.bin)
            if bin_full(bin_, self.table.block_side, self._filled):
                # its planned slot went to a block renamed up close
                b.outcome, b.failed_in = "failed", "SELECT"
                b.reason = full_reason(bin_, self.table.block_side)
                continue
            self._current = b
            self._why = f"{b.name} at ({b.xy[0]:.3f}, {b.xy[1]:.3f}) m -> {b.bin}"
            return E.NEXT
        placed = self.report.placed
        again = self.table.survey_again - self._looks_again
        if survey_again(again, placed - self._placed_at_plan, placed, self.request.count):
            self._looks_again += 1
            self._why = "the planned blocks are handled: surveying the table again"
            return E.LOOK_AGAIN
        self._why = "every requested block handled"
        return E.NONE_LEFT

    def _fail(self, reason: str) -> None:
        assert self._current is not None
        self._current.outcome, self._current.reason = "failed", reason
        self._current.failed_in = self._state.value
        self._why = reason

    def _camera_above_block(self) -> None:
        b = self._current
        assert b is not None
        h = self.table.block_side + self.cfg.approach_height
        tc = self.table_clock
        q = solve_on_arrival(
            self.mover, self.rig.servo_map, self.rig.clock.now(), lambda t: tc.xy(b, t), h,
            self._q(), tc.moving,
        )  # fmt: skip
        self.mover.move(q, f"above {b.name}")

    def _approach(self) -> Event:
        try:
            self._camera_above_block()
        except UnreachableError as e:
            self._fail(f"cannot reach above the block: {e}")
            return E.SKIP
        return E.OK

    def _align(self) -> Event:
        b = self._current
        assert b is not None
        b.attempts += 1
        acfg, tc = task_align_config(self.table, self.cfg), self.table_clock
        aligner = Aligner.from_rig(
            self.rig, tracking_config(acfg, self.cfg) if tc.moving else acfg,
            fiducials=self.fiducials, measure=self.measure, on_frame=self._on_align_frame,
            camera=self.camera,
        )  # fmt: skip
        if tc.moving:
            aligner.law = tracking_law(aligner)
            if tc.turns and not self.rig.model.has_wrist_roll:
                follow_rotation(aligner)
        try:
            xy = tuple(tc.xy(b, self.rig.clock.now())) if tc.moving else b.xy
            choose = choose_near(
                self.rig.model, self.rig.camera_model, self._q(), xy, self.table.block_side
            )
            r = aligner.run(choose=choose)
        except AlignError as e:
            return self._align_lost(str(e))
        if self.listener is not None:
            self.listener.alignment(b.name, r)
        tol = self.cfg.align_tol_px
        if self.figures is not None:
            self.report.figures.append(save_figure(self.figures, b.name, b.attempts, r, tol))
        near = near_enough(r, tol)
        if near:
            self.report.events.append(f"{b.name}: aligned to {r.final_error_px:.2f} px (timeout)")
        if r.outcome is AlignOutcome.ALIGNED or near:
            if (stop := self._confirm_class(r)) is not None:
                return stop
            b.final_rms_px = r.final_error_px
            self._aligned = r
            if tc.moving:  # where the block is, from close up, and when
                s = r.steps[-1]
                T = grasp_pose(self.rig.model, self.rig.camera_model, s, self.table.block_side)
                tc.seen(b, T[:2, 3], s.t)
            self._why = f"RMS {r.final_error_px:.3f} px"
            return E.OK
        if r.outcome is AlignOutcome.LOST:
            return self._align_lost(r.reason)
        self._fail(f"alignment {r.outcome.value}: {r.reason}")
        return E.FAILED

    def _on_align_frame(self, frame: Frame) -> None:
        self._last_frame = frame
        if self.listener is not None:
            self.listener.frame(frame, self.rig)

    def _confirm_class(self, r: AlignResult) -> Event | None:
        """Detect again at close range, above the aligned block: its class decides the bin
        (:mod:`picker.task.relabel`). FAILED when the block is given up, else None."""
        b = self._current
        assert b is not None and self._last_frame is not None
        scale = self.table.block_side / self.table.square_side  # block outline / square
        seen = label_at(self.detector.detect(self._last_frame), r.steps[-1].features_px, scale)
        stop = confirm_class(b, seen, self.report, self.request, self.table, self._filled)
        if stop is None:
            return None
        self._fail(stop[1])
        b.outcome = stop[0]
        return E.FAILED

    def _align_lost(self, reason: str) -> Event:
        b = self._current
        assert b is not None
        if b.attempts > self.cfg.align_retries:
            self._fail(f"fiducials lost {b.attempts} times ({reason})")
            return E.FAILED
        self._why = f"fiducials lost ({reason}); surveying again"
        self.report.events.append(f"{b.name}: {self._why}")
        self._queue.insert(0, b)
        return E.LOST

    def _grasp(self) -> Event:
        return grasp(self)

    def _still_held(self) -> bool:
        s = self.rig.arm.read_gripper()
        return still_held(s, self.table.block_side, self.cfg.grasp_opening_tol)

    def _dropped(self, where: str) -> Event:
        b = self._current
        assert b is not None
        self._holding = False
        self._why = f"{b.name} dropped {where} (the fingers closed past the block)"
        self.report.events.append(self._why)
        b.attempts = 0
        self._queue.insert(0, b)
        self.rig.arm.set_gripper(self.rig.servo_map.gripper.max_opening)
        return E.DROPPED

    def _lift(self) -> Event:
        vertical_to(self.mover, self.rig.model, self.cfg.lift_height, "lift")
        return E.OK if self._still_held() else self._dropped("while lifting")

    def _transport(self) -> Event:
        b = self._current
        assert b is not None
        c = bin_slot(self.table.bin(b.bin), self.table.block_side, self._filled.get(b.bin, 0))
        yaw = place_yaw(tool_yaw(self.rig.model.fk(self._q(), "tool")))  # square to the bin
        T = tool_down(c[0], c[1], self.cfg.lift_height, yaw)
        try:
            _, q = self.mover.quarter_pose(T, self._q())
        except UnreachableError as e:
            # the check before the grasp found it reachable: a fault of the plan, not the arm
            raise UnsafeCommandError(f"the bin is out of reach from here: {e}") from None
        self.mover.move(q, f"to {b.bin}")
        return E.OK if self._still_held() else self._dropped(f"on the way to {b.bin}")

    def _place(self) -> Event:
        height = self.table.block_side / 2 + self.cfg.place_clearance
        vertical_to(self.mover, self.rig.model, height, "place")
        return E.OK

    def _release(self) -> Event:
        b = self._current
        assert b is not None
        self.rig.arm.set_gripper(self.rig.servo_map.gripper.max_opening)
        settle_gripper(self.rig.arm, self.rig.clock)
        self._holding = False
        self._filled[b.bin] = self._filled.get(b.bin, 0) + 1
        b.outcome, b.reason = "placed", ""
        self._why = f"{b.name} in {b.bin}"
        return E.OK

    def _retreat(self) -> Event:
        vertical_to(self.mover, self.rig.model, self.cfg.lift_height, "retreat")
        return E.OK

    def _done(self) -> Event:
        self.mover.move(self.rig.q_home, "home")
        # the report says where the blocks left on a moving table are now, not when seen
        self.table_clock.refresh(self.report.blocks, self.rig.clock.now())
        return E.OK

    def _fault(self) -> Event:
        errors = self.rig.arm.stop()
        self.report.reason = self._fault_reason + (
            f" (while stopping: {errors[0]})" if errors else ""
        )
        for b in self.report.blocks:
            if b.outcome is None:
                b.outcome, b.reason = "failed", f"run ended in FAULT: {self._fault_reason}"
                b.failed_in = "FAULT"
        return E.OK
