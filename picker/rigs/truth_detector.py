"""A detector that reads the renderer's ground truth: for tests of the task logic alone.

Not a stand-in for the Faster R-CNN in use: ``picker run`` takes it only when asked
(``--detector truth``), to tell a detector's mistakes from the rest of the pipeline's, and
it is the upper bound the trained detector is measured against.
"""

from __future__ import annotations

from picker.detection.detection import Detection
from picker.interfaces import Frame, TruthSource


class TruthDetector:
    """Boxes and labels of the blocks in the last frame the simulated camera rendered.

    Args:
        camera: the simulated camera whose frames are detected (its ``last_truth``).
        min_visible: fiducials that must be visible for a block to count as seen.
    """

    classes: tuple[str, ...] = ()

    def __init__(self, camera: TruthSource, min_visible: int = 0) -> None:
        self.camera = camera
        self.min_visible = min_visible

    def detect(self, frame: Frame) -> list[Detection]:
        truth = self.camera.last_truth
        if truth is None:
            return []
        return [
            Detection(
                (float(b.box_px[0]), float(b.box_px[1]), float(b.box_px[2]), float(b.box_px[3])),
                b.label,
                1.0,
            )
            for b in truth.in_view()
            if b.box_px is not None
            if int(b.fiducials_visible.sum()) >= self.min_visible and not b.held
        ]
