"""A rerun recording of a pick-and-place run a user can open and follow.

Entities: ``camera/image`` (JPEG-compressed frames, so a run is megabytes, not gigabytes),
``camera/image/detections`` (boxes and labels), ``camera/image/fiducials`` (the aligned
features), ``world/arm/*`` (the arm's joint frames in 3D), ``world/blocks`` (simulated
blocks), ``task/state`` (a text log line per transition, with its reason) and
``task/align_error_px`` (each alignment's RMS error over time).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from picker.interfaces import Frame, Rig, WorldSource
from picker.visual_servo.align_result import AlignResult


class TaskRecorder:
    """Implements :class:`picker.task.machine.TaskListener` on a rerun recording file
    (visualisation sits below the task: it is told state names, it imports no task code).

    Args:
        path: the ``.rrd`` file to write.
        every: log every n-th camera frame (and the arm with it).
        jpeg_quality: compression of the logged frames (1-100).
    """

    def __init__(self, path: str | Path, every: int = 3, jpeg_quality: int = 75) -> None:
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Written beside the destination and moved over it by close(), once the run has
        # begun: a run that fails before its first transition leaves an existing file as
        # it was, and a reader never sees half a recording under the destination's name.
        self.partial = self.path.with_name(f".{self.path.name}.{os.getpid()}.partial")
        self.rec = rr.RecordingStream("picker-run")
        self.rec.save(str(self.partial))
        self.every, self.quality = every, jpeg_quality
        self._n = 0
        self.started = False

    def _time(self, t: float) -> None:
        self.rec.set_time("clock", duration=t)

    def transition(self, t: float, src: str, event: str, dst: str, reason: str) -> None:
        """A state change (names as in :mod:`picker.task.states`)."""
        self.started = True
        self._time(t)
        text = f"{src} --{event}--> {dst}" + (f": {reason}" if reason else "")
        level = "ERROR" if dst == "FAULT" else "INFO"
        self.rec.log("task/state", self.rr.TextLog(text, level=level))

    def frame(self, frame: Frame, rig: Rig) -> None:
        self._n += 1
        if self._n % self.every:
            return
        rr = self.rr
        self._time(frame.t)
        self.rec.log(
            "camera/image", rr.Image(frame.image, color_model="BGR").compress(self.quality)
        )
        q = rig.arm.read_positions()
        for name, T in rig.model.joint_poses(q).items():
            self.rec.log(
                f"world/arm/{name}", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])
            )
        if isinstance(rig, WorldSource):  # a simulated table: its blocks as they are
            world = rig.world
            side = world.blocks[0].side if world.blocks else 0.03
            centres = [b.T_world_block[:3, 3] - [0, 0, side / 2] for b in world.blocks]
            self.rec.log(
                "world/blocks",
                rr.Boxes3D(
                    centers=centres,
                    half_sizes=[[side / 2] * 3] * len(centres),
                    labels=[b.label for b in world.blocks],
                ),
            )

    def detections(self, frame: Frame, detections: list) -> None:
        self._time(frame.t)
        rr = self.rr
        self.rec.log(
            "camera/image", rr.Image(frame.image, color_model="BGR").compress(self.quality)
        )
        boxes = [d.box_px for d in detections]
        self.rec.log(
            "camera/image/detections",
            rr.Boxes2D(
                array=np.array(boxes).reshape(-1, 4),
                array_format=rr.Box2DFormat.XYXY,
                labels=[f"{d.label} {d.score:.2f}" for d in detections],
            ),
        )

    def alignment(self, block: str, result: AlignResult) -> None:
        for s in result.steps:
            self._time(s.t)
            if np.isfinite(s.error_rms_px):
                self.rec.log("task/align_error_px", self.rr.Scalars(s.error_rms_px))
            if np.isfinite(s.features_px).all():
                self.rec.log("camera/image/fiducials", self.rr.Points2D(s.features_px, radii=2.0))

    def close(self) -> Path | None:
        """Finish the file (its footer) and move it to the destination if the run began
        (else drop it); returns the path written, or None."""
        self.rec.flush()
        self.rec.disconnect()
        if not self.started:
            self.partial.unlink(missing_ok=True)
            return None
        os.replace(self.partial, self.path)
        return self.path
