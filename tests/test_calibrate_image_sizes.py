"""An image of another size among good ones is the one rejected, by name and size (not
every view, with the blame on --pattern/--size); `calibrate check` that finds no board is
an error naming the images, not "RMS nan px" and exit 0."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from _calib_helpers import CHESSBOARD, rendered_set, write_set

from picker.calibration.intrinsics import detect_views, read_images
from picker.camera import save_opencv_yaml, sim_camera
from picker.cli import main


def _odd_first(tmp_path: Path, n_good: int) -> Path:
    folder = tmp_path / "imgs"
    paths = write_set(rendered_set("chessboard"), folder, limit=n_good)
    small = cv2.resize(cv2.imread(str(paths[0])), (320, 240), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(folder / "a_small.png"), small)  # sorts first
    return folder


def test_the_odd_image_is_rejected_not_the_good_ones(tmp_path: Path) -> None:
    folder = _odd_first(tmp_path, 3)
    paths = sorted(folder.iterdir())
    assert paths[0].name == "a_small.png"
    records, size = detect_views(read_images(paths), CHESSBOARD)
    assert size == (640, 480)
    reasons = {r.name: r.reason for r in records}
    assert reasons["a_small.png"] == "image size 320x240 differs from 640x480"
    assert [r.name for r in records if r.detection is not None and not r.reason] == [
        p.name for p in paths[1:]
    ]


def test_cli_names_the_odd_image_and_its_size(tmp_path: Path, capsys) -> None:
    folder = _odd_first(tmp_path, 2)
    argv = ["calibrate", "camera", "--images", str(folder), "--size", "9x6", "--quiet"]
    argv += ["--square", "0.018", "--min-views", "3"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "only 2 usable views of 3 images" in err[0]
    assert "a_small.png (320x240)" in err[0] and "--pattern" not in err[0], err[0]


def test_check_with_no_board_found_is_an_error(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "blank"
    folder.mkdir()
    for name in ("b1.png", "b2.png"):
        cv2.imwrite(str(folder / name), np.full((480, 640, 3), 128, np.uint8))
    cam = tmp_path / "cam.yaml"
    save_opencv_yaml(sim_camera(), cam)
    argv = ["calibrate", "check", "--calibration", str(cam), "--images", str(folder)]
    argv += ["--out", str(tmp_path / "check"), "--quiet"]
    assert main(argv) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "b1.png" in err[0] and "b2.png" in err[0], err
    assert "found in none" in err[0]
    assert "nan" not in cap.out + cap.err
