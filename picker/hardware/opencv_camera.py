"""The real camera on ``cv2.VideoCapture``: a USB device, a video file, or a folder of images.

A grabber thread reads frames as they come and keeps only the newest, stamped with its
capture time, so :meth:`OpenCVCamera.read` never returns a stale buffered frame (it waits
for one newer than the last it returned). Frames the consumer never saw are counted as
superseded; gaps longer than 1.5 frame periods on a live device are counted as dropped.

Sources:
    * a device index (``0`` or ``"0"``): width, height and fps are set and read back (a
      mismatch is recorded in :attr:`OpenCVCamera.mismatches`, or raised with
      ``strict=True``); auto-exposure and autofocus are locked where the driver allows
      (:attr:`OpenCVCamera.locks` says which took);
    * a video file: replayed at its own frame rate (``realtime=False``: as fast as read);
    * a folder of images (a recorded session): OpenCV's image-sequence reader on the
      files' printf pattern (``frame%04d.png``), at ``fps`` (default 30).

Usage (an illustration, not run)::

        with OpenCVCamera("session/", model=load_camera("calibration/usb.yaml")) as cam:
            frame = cam.read()  # Frame(image BGR uint8, t [s], index)
"""

from __future__ import annotations

import os
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from picker.camera import CameraModel
from picker.errors import PickerError
from picker.interfaces import Frame

__all__ = [
    "CameraEndOfStream",
    "CameraError",
    "CameraOpenError",
    "CameraSettingsError",
    "CameraStats",
    "CameraTimeoutError",
    "OpenCVCamera",
    "configure_capture",
    "image_sequence_pattern",
]

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


class CameraError(PickerError):
    """A camera problem; the message names the device."""


class CameraOpenError(CameraError):
    """The device, file or folder does not open."""


class CameraTimeoutError(CameraError):
    """No new frame arrived within the timeout."""


class CameraEndOfStream(CameraError):
    """A video file or image folder has no more frames."""


class CameraSettingsError(CameraError):
    """The driver did not take a requested width, height or fps (with ``strict=True``)."""


@dataclass
class CameraStats:
    """Counters since the camera opened.

    Attributes:
        grabbed: frames the grabber thread read.
        delivered: frames :meth:`OpenCVCamera.read` returned.
        superseded: frames replaced by a newer one before anyone read them.
        dropped: gaps of more than 1.5 frame periods (frames the driver lost; devices only).
        latency_s: for each delivered frame, read-return time minus capture time.
    """

    grabbed: int = 0
    delivered: int = 0
    superseded: int = 0
    dropped: int = 0
    latency_s: list[float] = field(default_factory=list)


def image_sequence_pattern(folder: Path) -> tuple[str, int]:
    """The printf pattern OpenCV's image-sequence reader needs for a folder, and its first
    index: ``frame0007.png ... -> ("frame%04d.png", 7)``.

    Raises:
        CameraOpenError: no images, or names that are not one prefix + number + suffix.
    """
    names = sorted(p.name for p in folder.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    if not names:
        raise CameraOpenError(f"{folder}: no images in the folder")
    parsed = [re.fullmatch(r"(.*?)(\d+)(\.[A-Za-z]+)", n) for n in names]
    if not all(parsed):
        bad = next(n for n, m in zip(names, parsed, strict=True) if not m)
        raise CameraOpenError(
            f"{folder}: image {bad!r} has no frame number; name them like frame0000.png"
        )
    padded = any(len(m.group(2)) > 1 and m.group(2).startswith("0") for m in parsed if m)
    keys = {(m.group(1), len(m.group(2)) if padded else 0, m.group(3)) for m in parsed if m}
    if len(keys) != 1:
        raise CameraOpenError(
            f"{folder}: images do not share one naming pattern (prefix, digits, suffix): "
            f"{sorted(keys)[:3]}"
        )
    prefix, width, suffix = keys.pop()
    numbers = sorted(int(m.group(2)) for m in parsed if m)
    if numbers != list(range(numbers[0], numbers[0] + len(numbers))):
        raise CameraOpenError(f"{folder}: frame numbers are not consecutive: {numbers[:12]}")
    digits = f"%0{width}d" if width else "%d"
    return f"{prefix}{digits}{suffix}", numbers[0]


def configure_capture(
    cap: cv2.VideoCapture,
    source: str,
    width: int | None = None,
    height: int | None = None,
    fps: float | None = None,
    lock_exposure: bool = True,
    lock_focus: bool = True,
    strict: bool = False,
) -> tuple[list[str], dict[str, bool]]:
    """Set a capture's mode and read it back; lock auto-exposure and autofocus if it can.

    Call before any frame is read (OpenCV captures are not safe to set while another thread
    reads them).

    Returns:
        ``(mismatches, locks)``: ``["width: asked 1280, the driver gives 640", ...]`` and
        ``{"exposure": True, "focus": False}`` (which locks the driver took).

    Raises:
        CameraSettingsError: a mismatch with ``strict=True`` (the capture is released).
    """
    mismatches: list[str] = []
    locks: dict[str, bool] = {}
    for prop, value, name in (
        (cv2.CAP_PROP_FRAME_WIDTH, width, "width"),
        (cv2.CAP_PROP_FRAME_HEIGHT, height, "height"),
        (cv2.CAP_PROP_FPS, fps, "fps"),
    ):
        if value is None:
            continue
        cap.set(prop, float(value))
        got = cap.get(prop)
        if abs(got - float(value)) > (0.5 if name == "fps" else 0):
            mismatches.append(f"{name}: asked {value:g}, the driver gives {got:g}")
    if mismatches and strict:
        cap.release()
        raise CameraSettingsError(f"camera {source}: " + "; ".join(mismatches))
    cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
    if lock_exposure:
        # V4L2: 1 = manual; DirectShow and others: 0.25 = manual.
        locks["exposure"] = any(
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, v) and cap.get(cv2.CAP_PROP_AUTO_EXPOSURE) == v
            for v in (1.0, 0.25)
        )
    if lock_focus:
        locks["focus"] = bool(cap.set(cv2.CAP_PROP_AUTOFOCUS, 0)) and (
            cap.get(cv2.CAP_PROP_AUTOFOCUS) == 0
        )
    return mismatches, locks


def _is_index(source: object) -> bool:
    return isinstance(source, int) or (isinstance(source, str) and source.isdigit())


class OpenCVCamera:
    """Implements :class:`picker.interfaces.Camera` on ``cv2.VideoCapture``.

    Args:
        source: device index, video file, or folder of images.
        model: the camera's calibration; default a nominal pinhole (f = width, centred),
            with :attr:`calibrated` False.
        width, height, fps: requested mode (devices; ``fps`` also paces image folders).
        timeout_s: :meth:`read` waits this long for a new frame.
        lock_exposure, lock_focus: turn off auto-exposure / autofocus (devices).
        realtime: files: replay at their frame rate, keeping only the newest frame as a
            live camera does (default); False: deliver every frame, as fast as they are read.
        strict: raise :class:`CameraSettingsError` when a requested mode is not taken.

    Raises:
        CameraOpenError: the source does not open or yields no first frame.
    """

    #: ``read()`` waits for the next frame: the camera's frame period paces a control loop.
    paced: bool = True

    def __init__(
        self,
        source: str | int | Path,
        *,
        model: CameraModel | None = None,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        timeout_s: float = 2.0,
        lock_exposure: bool = True,
        lock_focus: bool = True,
        realtime: bool = True,
        strict: bool = False,
    ) -> None:
        self.source = str(source)
        self.timeout_s = timeout_s
        self.stats = CameraStats()
        self.mismatches: list[str] = []
        self.locks: dict[str, bool] = {}
        self.is_device = _is_index(source)
        self._cap = self._open(source)
        if self.is_device:
            self.mismatches, self.locks = configure_capture(
                self._cap, self.source, width, height, fps, lock_exposure, lock_focus, strict
            )
        file_fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps or (file_fps if file_fps and file_fps > 0 else 30.0))
        self._pace = (not self.is_device) and realtime
        self._lock = threading.Condition()
        self._latest: tuple[np.ndarray, float, int] | None = None
        self._last_index = -1
        self._ended = False
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._grab_loop, name=f"camera {source}", daemon=True
        )
        self._thread.start()
        first = self._wait_new(timeout_s, opening=True)
        h, w = first[0].shape[:2]
        self.width, self.height = w, h
        self.calibrated = model is not None
        if model is not None and model.size != (w, h):
            self.close()
            raise CameraOpenError(
                f"camera {self.source}: frames are {w}x{h} but the calibration is for "
                f"{model.width}x{model.height}"
            )
        self.model = model or CameraModel(
            np.array([[float(w), 0, (w - 1) / 2], [0, float(w), (h - 1) / 2], [0, 0, 1]]),
            np.zeros(5),
            w,
            h,
        )
        self._pending: tuple[np.ndarray, float, int] | None = first  # the first read()

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the frames [px]."""
        return self.width, self.height

    # -- opening ------------------------------------------------------------------------

    def _open(self, source: str | int | Path) -> cv2.VideoCapture:
        if _is_index(source):
            _quiet_opencv()
            cap = cv2.VideoCapture(int(str(source)))
            if not cap.isOpened():
                raise CameraOpenError(f"camera device {source} does not open (no such camera?)")
            return cap
        path = Path(str(source))
        if path.is_dir():
            pattern, first = image_sequence_pattern(path)
            # OpenCV looks for a pattern's first frame only among 0..4; given a real file
            # name (zero-padded) it derives the pattern and starts there.
            name = pattern % first if "%0" in pattern or first > 4 else pattern
            cap = cv2.VideoCapture(str(path / name), cv2.CAP_IMAGES)
            if not cap.isOpened():
                raise CameraOpenError(f"{path}: OpenCV cannot read the images as a sequence")
            return cap
        if not path.exists():
            raise CameraOpenError(f"{path}: no such video file, folder or camera index")
        cap = cv2.VideoCapture(str(path))
        if not cap.isOpened():
            raise CameraOpenError(f"{path}: OpenCV cannot open it as a video")
        return cap

    # -- the grabber thread -----------------------------------------------------------------

    def _grab_loop(self) -> None:
        period = 1.0 / self.fps if self.fps > 0 else 0.0
        t_next = time.monotonic()
        t_prev: float | None = None
        index = 0
        while not self._stop.is_set():
            try:
                ok, image = self._cap.read()
            except cv2.error as e:  # a driver failure ends the stream, it does not hang read()
                with self._lock:
                    self._error = str(e)
                    self._lock.notify_all()
                return
            t = time.monotonic()
            if not ok or image is None:
                with self._lock:
                    self._ended = True
                    self._lock.notify_all()
                return
            if image.ndim == 2:
                image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
            with self._lock:
                if not self.is_device and not self._pace:
                    # Consumer-paced replay: wait until the last frame has been taken.
                    while (
                        self._latest is not None
                        and self._latest[2] > self._last_index
                        and not self._stop.is_set()
                    ):
                        self._lock.wait(0.05)
                if self._latest is not None and self._latest[2] > self._last_index:
                    self.stats.superseded += 1
                self._latest = (image, t, index)
                self.stats.grabbed += 1
                if self.is_device and t_prev is not None and period and t - t_prev > 1.5 * period:
                    self.stats.dropped += int(round((t - t_prev) / period)) - 1
                self._lock.notify_all()
            t_prev = t
            index += 1
            if self._pace:
                t_next += period
                delay = t_next - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)

    def _wait_new(self, timeout: float, opening: bool = False) -> tuple[np.ndarray, float, int]:
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._latest is None or self._latest[2] <= self._last_index:
                if self._error is not None:
                    raise CameraError(f"camera {self.source}: {self._error}")
                if self._ended:
                    if opening:
                        raise CameraOpenError(f"camera {self.source}: opened but gave no frame")
                    raise CameraEndOfStream(f"camera {self.source}: no more frames")
                left = deadline - time.monotonic()
                if left <= 0:
                    kind = CameraOpenError if opening else CameraTimeoutError
                    raise kind(f"camera {self.source}: no frame within {timeout:g} s")
                self._lock.wait(left)
            image, t, index = self._latest
            self._last_index = index
            return image, t, index

    # -- Camera protocol ----------------------------------------------------------------------

    def read(self) -> Frame:
        """The newest frame not returned before (waits up to ``timeout_s`` for one).

        Raises:
            CameraTimeoutError: no new frame in time (names the device).
            CameraEndOfStream: a file or folder has been read to its end.
        """
        if self._pending is not None:
            image, t, index = self._pending
            self._pending = None
        else:
            image, t, index = self._wait_new(self.timeout_s)
        self.stats.delivered += 1
        self.stats.latency_s.append(time.monotonic() - t)
        return Frame(image=image, t=t, index=index)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        self._cap.release()

    def __enter__(self) -> OpenCVCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> str:
        """One line: source, size, fps, locks, mismatches."""
        locks = ", ".join(f"{k} {'locked' if v else 'NOT locked'}" for k, v in self.locks.items())
        s = f"{self.source}: {self.width}x{self.height} at {self.fps:g} fps"
        if locks:
            s += f"; {locks}"
        if self.mismatches:
            s += "; mismatch: " + "; ".join(self.mismatches)
        return s


def _quiet_opencv() -> None:
    """Silence OpenCV's warnings for devices that do not open (we report those ourselves)."""
    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except AttributeError:
        os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
