"""The real camera backend on the real cv2.VideoCapture path, with a video file and an image
folder written from rendered frames. (No webcam here: the device tests only check that a
missing device fails cleanly; `picker camera list` finds nothing on these machines.)"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from _calib_helpers import CHESSBOARD, rendered_set

from picker.calibration.capture import ViewSelector
from picker.camera import CameraModel, sim_camera
from picker.cli import main
from picker.hardware.camera_probe import check_camera, list_devices
from picker.hardware.opencv_camera import (
    CameraEndOfStream,
    CameraOpenError,
    CameraTimeoutError,
    OpenCVCamera,
    image_sequence_pattern,
)
from picker.interfaces import Camera


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    return [v.image for v in rendered_set("chessboard").views[:12]]


@pytest.fixture(scope="module")
def folder(frames, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("session")
    for i, f in enumerate(frames):
        cv2.imwrite(str(d / f"frame{i + 3:04d}.png"), f)  # a recording need not start at 0
    return d


@pytest.fixture(scope="module")
def video(frames, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("video") / "session.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (640, 480))
    assert w.isOpened()
    for f in frames:
        w.write(f)
    w.release()
    return path


def read_all(cam: OpenCVCamera) -> list:
    out = []
    while True:
        try:
            out.append(cam.read())
        except CameraEndOfStream:
            return out


def test_image_folder_replays_every_frame_exactly(folder: Path, frames) -> None:
    assert image_sequence_pattern(folder) == ("frame%04d.png", 3)
    with OpenCVCamera(folder, model=sim_camera(), realtime=False) as cam:
        assert isinstance(cam, Camera) and cam.calibrated and cam.size == (640, 480)
        got = read_all(cam)
    assert [f.index for f in got] == list(range(len(frames)))
    for f, ref in zip(got, frames, strict=True):
        np.testing.assert_array_equal(f.image, ref)
    assert all(b.t >= a.t for a, b in zip(got, got[1:], strict=False))


def test_video_file_replays_in_order(video: Path, frames) -> None:
    with OpenCVCamera(video, realtime=False) as cam:
        assert cam.fps == pytest.approx(25.0)
        got = read_all(cam)
    assert len(got) == len(frames)
    for f, ref in zip(got, frames, strict=True):  # MJPG is lossy: close, not equal
        assert np.abs(f.image.astype(int) - ref).mean() < 3.0


def test_realtime_replay_keeps_only_the_newest_frame(video: Path) -> None:
    with OpenCVCamera(video, fps=50.0) as cam:  # a slow consumer of a 50 fps stream
        first = cam.read()
        time.sleep(0.1)  # ~5 frame periods pass
        later = cam.read()
        assert later.index >= first.index + 3  # not the next buffered frame: the newest
        assert cam.stats.superseded >= 2
        assert time.monotonic() - later.t < 0.05  # captured just now, not stale


def test_no_new_frame_within_the_timeout_names_the_device(folder: Path) -> None:
    with OpenCVCamera(folder, fps=2.0, timeout_s=0.05) as cam:
        cam.read()
        with pytest.raises(CameraTimeoutError, match=f"camera {folder}: no frame within 0.05 s"):
            cam.read()


def test_open_errors(tmp_path: Path, folder: Path) -> None:
    with pytest.raises(CameraOpenError, match="no such video file"):
        OpenCVCamera(tmp_path / "missing.avi")
    (tmp_path / "bad").mkdir()
    cv2.imwrite(str(tmp_path / "bad" / "a.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(CameraOpenError, match="no frame number"):
        OpenCVCamera(tmp_path / "bad")
    small = CameraModel(
        np.array([[300.0, 0, 160], [0, 300, 120], [0, 0, 1]]), np.zeros(5), 320, 240
    )
    with pytest.raises(
        CameraOpenError, match="frames are 640x480 but the calibration is for 320x240"
    ):
        OpenCVCamera(folder, model=small)
    with pytest.raises(CameraOpenError, match="camera device 41 does not open"):
        OpenCVCamera(41)


def test_check_reports_fps_and_writes_a_snapshot(video: Path, tmp_path: Path, capsys) -> None:
    with OpenCVCamera(video, fps=100.0) as cam:
        out = check_camera(cam, 0.3, tmp_path / "snap.png")
    assert out["frames"] >= 5 and out["fps"] > 10
    assert cv2.imread(out["snapshot"]).shape == (480, 640, 3)
    snap = tmp_path / "cli.png"
    argv = ["camera", "check", "--device", str(video), "--seconds", "0.2", "--snapshot", str(snap)]
    assert main([*argv, "--json"]) == 0
    res = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert res["size"] == [640, 480] and res["frames"] >= 1 and snap.is_file()


def test_camera_list_without_a_webcam(capsys) -> None:
    found = list_devices(2)
    if found:
        pytest.skip("a camera is attached here; this test is for machines without one")
    assert main(["camera", "list", "--max-index", "2"]) == 0
    assert "no camera device opens" in capsys.readouterr().out


def test_selector_keeps_sharp_new_views_only(frames) -> None:
    sel = ViewSelector(CHESSBOARD, wanted=3)
    assert sel.offer(frames[0], "a") == (True, "kept")
    kept, why = sel.offer(frames[0], "again")
    assert not kept and why.startswith("too like a kept view")
    kept, why = sel.offer(cv2.GaussianBlur(frames[1], (0, 0), 2.5), "blurred")
    assert not kept and why.startswith("blurred")
    kept, why = sel.offer(np.full_like(frames[1], 128), "blank")
    assert not kept and why == "board not found"
    for i, f in enumerate(frames[1:]):
        sel.offer(f, f"v{i}")
    assert sel.done and len(sel.kept) == 3
    prog = sel.progress()
    assert set(prog) == {"X", "Y", "Size", "Skew"} and all(0 <= v <= 1 for v in prog.values())
    assert "views 3/3" in sel.status_line()


def test_live_capture_on_a_recorded_session(folder: Path, capsys) -> None:
    """`calibrate camera --live` on an image folder: the live path end to end (no webcam)."""
    argv = ["calibrate", "camera", "--live", "--device", str(folder), "--views", "20"]
    argv += ["--size", "9x6", "--square", "0.018", "--json"]
    assert main(argv) == 0
    cap = capsys.readouterr()
    res = json.loads(cap.out)
    assert "end of" in cap.err and "views 1" in cap.err  # progress lines, then the end
    assert 8 <= len(res["used"]) <= 12
    assert abs(res["fx"] - sim_camera().fx) / sim_camera().fx < 0.01


def test_a_mode_the_driver_does_not_take_is_reported(video: Path) -> None:
    """Width/height/fps are set and read back; a video file (no webcam here) keeps 640x480,
    which is the mismatch case: reported, or raised with strict=True."""
    from picker.hardware.opencv_camera import CameraSettingsError, configure_capture

    cap = cv2.VideoCapture(str(video))
    mismatches, locks = configure_capture(cap, str(video), 1280, 720, lock_exposure=False)
    assert mismatches == [
        "width: asked 1280, the driver gives 640",
        "height: asked 720, the driver gives 480",
    ]
    assert locks == {"focus": False}  # a file has no autofocus to lock
    with pytest.raises(CameraSettingsError, match=f"camera {video}: width: asked 1280"):
        configure_capture(cap, str(video), 1280, strict=True)
