"""A camera that must keep delivering fresh frames: no new frame for too long is a fault."""

from __future__ import annotations

from picker.errors import PickerError
from picker.interfaces import Camera, Clock, Frame


class StaleCameraError(PickerError):
    """The camera delivered no fresh frame within the allowed time (frozen or unplugged)."""


class FreshFrames:
    """Wraps a camera; ``read()`` raises :class:`StaleCameraError` when the frames stop.

    A frame is fresh when its index is new. Repeated (frozen) frames are tolerated for up to
    ``timeout_s`` on the clock since the last fresh one, then the read fails, so the task
    stops the arm rather than servo on an image that no longer changes.

    Example:
        >>> from picker.clock import SimClock
        >>> import numpy as np
        >>> class Frozen:
        ...     paced, model = False, None
        ...     def read(self): return Frame(np.zeros((2, 2, 3), np.uint8), 0.0, 7)
        ...     def close(self): pass
        >>> clock = SimClock(); cam = FreshFrames(Frozen(), clock, 0.2)
        >>> _ = cam.read(); clock.sleep(0.3)
        >>> cam.read()
        Traceback (most recent call last):
        ...
        picker.task.watchdog.StaleCameraError: no fresh camera frame for 0.30 s (frame 7 ...)
    """

    def __init__(self, camera: Camera, clock: Clock, timeout_s: float = 0.2) -> None:
        self.camera, self.clock, self.timeout_s = camera, clock, timeout_s
        self.model = camera.model
        self.paced = camera.paced
        self._last_index: int | None = None
        self._t_fresh = clock.now()

    def read(self) -> Frame:
        frame = self.camera.read()
        now = self.clock.now()
        if frame.index != self._last_index:
            self._last_index = frame.index
            self._t_fresh = now
        elif now - self._t_fresh > self.timeout_s:
            raise StaleCameraError(
                f"no fresh camera frame for {now - self._t_fresh:.2f} s (frame {frame.index} "
                f"repeated; limit {self.timeout_s:g} s)"
            )
        return frame

    def close(self) -> None:
        self.camera.close()
