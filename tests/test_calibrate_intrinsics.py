"""Intrinsics on rendered chessboard and ChArUco sets: against the simulator's true camera,
outlier rejection, too few views, the rational model, the report, JSON and the files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from _calib_helpers import CHARUCO, CHESSBOARD, cached_sim_capture, rendered_set, write_set

from picker.calibration.intrinsics import (
    TooFewViewsError,
    ViewRecord,
    calibrate_intrinsics,
    list_images,
    save_result,
)
from picker.calibration.report import format_intrinsics
from picker.camera import load_camera, sim_camera
from picker.cli import _calibration_sources as sources
from picker.cli import main

SIZE = (640, 480)


def fresh_records(kind: str) -> list[ViewRecord]:
    """Copies of a cached set's records (calibration marks them in place)."""
    return [
        ViewRecord(
            v.record.name, detection=v.record.detection, edge_width_px=v.record.edge_width_px
        )
        for v in rendered_set(kind).views
    ]


def rel_err(cam, truth) -> dict[str, float]:
    return {
        n: abs(getattr(cam, n) - getattr(truth, n)) / getattr(truth, n)
        for n in ("fx", "fy", "cx", "cy")
    }


def test_cli_sim_recovers_the_true_camera(capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's target: within 0.3 % with RMS below 0.15 px (default board and views)."""
    monkeypatch.setattr(sources, "sim_capture", cached_sim_capture)
    assert main(["calibrate", "camera", "--sim", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("rms_px", "fx", "fy", "cx", "cy", "dist", "used", "rejected", "std"):
        assert key in out
    assert out["rms_px"] < 0.15
    assert len(out["used"]) >= 15 and len(out["dist"]) == 5
    for n, e in out["error_percent"].items():
        assert abs(e) < 0.3, (n, e)
    assert out["std"]["fx"] < 2.0 and out["std"]["cx"] < 0.5
    assert out["coverage"]["regions_hit"] == 9


def test_chessboard_set_calibrates_to_the_truth() -> None:
    res = calibrate_intrinsics(fresh_records("chessboard"), SIZE, CHESSBOARD)
    assert res.rms_px < 0.15
    assert max(rel_err(res.camera, sim_camera()).values()) < 0.004
    err = np.abs(res.camera.dist[:4] - sim_camera().dist[:4])
    assert np.all(err < [0.01, 0.1, 5e-4, 5e-4]), err
    text = format_intrinsics(res)
    assert "overall RMS" in text and "fx" in text and "coverage" in text
    assert all(v.name in text for v in res.views)


def test_charuco_set_calibrates_to_the_truth() -> None:
    res = calibrate_intrinsics(fresh_records("charuco"), SIZE, CHARUCO)
    assert res.rms_px < 0.15
    assert max(rel_err(res.camera, sim_camera()).values()) < 0.005
    assert all(v.detection.method == "charuco" for v in res.used)


def test_an_outlier_view_is_rejected_and_the_calibration_redone() -> None:
    recs = fresh_records("chessboard")
    bad = recs[3]
    rng = np.random.default_rng(0)
    noisy = bad.detection.corners_px + rng.normal(0, 1.5, bad.detection.corners_px.shape)
    bad.detection = type(bad.detection)(
        noisy, bad.detection.object_points, bad.detection.ids, "sb", 0.0
    )
    res = calibrate_intrinsics(recs, SIZE, CHESSBOARD)
    assert not bad.used and bad.reason.startswith("outlier (RMS")
    assert len(res.used) == len(recs) - 1
    assert res.rms_px < 0.15  # redone without it
    assert [r["image"] for r in res.to_json()["rejected"]] == [bad.name]


def test_fewer_than_eight_views_are_refused() -> None:
    recs = fresh_records("chessboard")[:7]
    with pytest.raises(TooFewViewsError, match="only 7 usable views.*at least 8.*nothing written"):
        calibrate_intrinsics(recs, SIZE, CHESSBOARD)


def test_rational_model_and_fixed_aspect() -> None:
    res = calibrate_intrinsics(
        fresh_records("chessboard"), SIZE, CHESSBOARD, model=8, fix_aspect=True
    )
    assert res.camera.dist.shape == (8,) and res.camera.rational
    assert res.camera.fx == pytest.approx(res.camera.fy, rel=1e-9)
    assert "k6" in res.std and res.rms_px < 0.15
    assert max(rel_err(res.camera, sim_camera()).values()) < 0.01


def test_files_read_back_by_filestorage_and_yaml(tmp_path: Path) -> None:
    res = calibrate_intrinsics(fresh_records("chessboard"), SIZE, CHESSBOARD)
    cv_path, ros_path = tmp_path / "cam.yaml", tmp_path / "ros.yaml"
    assert save_result(res, cv_path) is None
    fs = cv2.FileStorage(str(cv_path), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat(), res.camera.K, rtol=1e-15)
    np.testing.assert_allclose(fs.getNode("distortion_coefficients").mat().ravel(), res.camera.dist)
    assert fs.getNode("image_width").real() == 640 and fs.getNode("image_height").real() == 480
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(res.rms_px)
    assert fs.getNode("nr_of_frames").real() == len(res.used)
    fs.release()
    assert load_camera(cv_path) == res.camera
    # Writing again keeps the previous file as .bak.
    bak = save_result(res, cv_path)
    assert bak == tmp_path / "cam.yaml.bak" and bak.is_file()
    save_result(res, ros_path, "ros")
    d = yaml.safe_load(ros_path.read_text())
    assert d["distortion_model"] == "plumb_bob" and d["image_width"] == 640
    np.testing.assert_allclose(np.reshape(d["camera_matrix"]["data"], (3, 3)), res.camera.K)
    fs = cv2.FileStorage(str(ros_path), cv2.FILE_STORAGE_READ)  # OpenCV reads ROS YAML too
    assert fs.getNode("camera_matrix").getNode("data").size() == 9
    fs.release()
    assert load_camera(ros_path) == res.camera


def test_cli_images_folder_report_and_files(tmp_path: Path, capsys) -> None:
    write_set(rendered_set("chessboard"), tmp_path / "imgs", limit=8)
    cv2.imwrite(str(tmp_path / "imgs" / "zz_blank.png"), np.full((480, 640, 3), 128, np.uint8))
    out = tmp_path / "calibration" / "usb.yaml"
    args = ["calibrate", "camera", "--images", str(tmp_path / "imgs"), "--size", "9x6"]
    args += ["--square", "0.018", "--out", str(out), "--format", "ros", "--quiet"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "zz_blank.png  rejected" in text and "pattern not found" in text
    assert "overall RMS reprojection error" in text
    assert yaml.safe_load(out.read_text())["camera_name"] == "camera"
    assert math.isfinite(load_camera(out).fx)
    assert len(list_images(tmp_path / "imgs")) == 9
    assert text.count("  used  ") == 8 and "images: 9, used 8, rejected 1" in text
