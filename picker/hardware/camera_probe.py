"""Probing cameras: which devices open and in what modes, and how a camera performs.

``picker camera list`` and ``picker camera check`` are thin wrappers of these.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from picker.hardware.opencv_camera import CameraEndOfStream, OpenCVCamera, _quiet_opencv

__all__ = ["PROBE_MODES", "check_camera", "list_devices"]

#: Modes ``picker camera list`` tries on each device.
PROBE_MODES = ((640, 480), (800, 600), (1280, 720), (1920, 1080))


def list_devices(max_index: int = 8) -> list[dict]:
    """Device indices that open, with the modes (width, height, fps) they accept.

    Returns:
        ``[{"index": 0, "backend": "V4L2", "modes": [[640, 480, 30.0], ...]}, ...]``;
        empty on a machine without cameras.
    """
    _quiet_opencv()
    found = []
    for i in range(max_index):
        cap = cv2.VideoCapture(i)
        if not cap.isOpened():
            cap.release()
            continue
        modes = []
        for w, h in PROBE_MODES:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, w)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
            got = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
            if got == (w, h):
                modes.append([w, h, float(cap.get(cv2.CAP_PROP_FPS))])
        found.append({"index": i, "backend": cap.getBackendName(), "modes": modes})
        cap.release()
    return found


def check_camera(cam: OpenCVCamera, seconds: float, snapshot: str | Path | None = None) -> dict:
    """Read for ``seconds``: fps achieved, drops and latency; optionally a snapshot PNG.

    Returns:
        ``{"frames", "seconds", "fps", "dropped", "superseded", "latency_ms_mean",
        "latency_ms_max", "size", "snapshot"}``.
    """
    t0 = time.monotonic()
    n0 = cam.stats.delivered
    lat0 = len(cam.stats.latency_s)
    last = None
    while time.monotonic() - t0 < seconds:
        try:
            last = cam.read()
        except CameraEndOfStream:
            break
    dt = max(time.monotonic() - t0, 1e-9)
    n = cam.stats.delivered - n0
    lat = np.array(cam.stats.latency_s[lat0:]) * 1e3
    out = {
        "source": cam.source,
        "frames": n,
        "seconds": dt,
        "fps": n / dt,
        "dropped": cam.stats.dropped,
        "superseded": cam.stats.superseded,
        "latency_ms_mean": float(lat.mean()) if lat.size else float("nan"),
        "latency_ms_max": float(lat.max()) if lat.size else float("nan"),
        "size": [cam.width, cam.height],
        "mismatches": cam.mismatches,
        "locks": cam.locks,
        "snapshot": None,
    }
    if snapshot is not None and last is not None:
        from picker.fileio import atomic_write_bytes

        ok, buf = cv2.imencode(".png", last.image)
        if ok:
            atomic_write_bytes(snapshot, buf.tobytes())
            out["snapshot"] = str(snapshot)
    return out
