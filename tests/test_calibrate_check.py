"""`picker calibrate check`: per-image corner and undistorted figures, the summary figure,
and residuals that tell a right calibration from a wrong one."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from _calib_helpers import CHESSBOARD, rendered_set, write_set

from picker.calibration.check import check_calibration
from picker.camera import CameraModel, save_opencv_yaml, sim_camera
from picker.cli import main


def test_check_writes_figures_and_reports_small_residuals(tmp_path: Path, capsys) -> None:
    imgs = tmp_path / "imgs"
    paths = write_set(rendered_set("chessboard"), imgs, limit=3)
    cam = tmp_path / "cam.yaml"
    save_opencv_yaml(sim_camera(), cam)
    out = tmp_path / "check"
    argv = ["calibrate", "check", "--calibration", str(cam), "--images", str(imgs)]
    argv += ["--size", "9x6", "--square", "0.018", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "overall RMS" in text and "over 3 of 3 images" in text
    for p in paths:
        corners = cv2.imread(str(out / f"{p.stem}_corners.png"))
        undist = cv2.imread(str(out / f"{p.stem}_undistorted.png"))
        original = cv2.imread(str(p))
        assert corners.shape == undist.shape == original.shape
        assert np.abs(undist.astype(int) - original).mean() > 5  # the distortion was removed
        assert (corners != original).any(axis=2).sum() > 500  # markers drawn
    summary = cv2.imread(str(out / "summary.png"))
    assert summary.shape == (560, 1240, 3)
    # The true camera explains the corners to well under a pixel ...
    rms_true = float(text.split("overall RMS ")[1].split()[0])
    assert rms_true < 0.15
    # ... and one 2 % off in focal length and 3 px off in centre does not.
    c = sim_camera()
    K = c.K.copy()
    K[0, 0] *= 1.02
    K[1, 1] *= 1.02
    K[0, 2] += 3
    wrong = check_calibration(CameraModel(K, c.dist, 640, 480), imgs, CHESSBOARD, tmp_path / "c3")
    assert wrong.rms_px > 3 * rms_true
