"""Bad inputs give one-line errors and exit code 2, never tracebacks."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from _calib_helpers import rendered_set, write_set

from picker.camera import CameraModel, save_opencv_yaml
from picker.cli import main

K = np.array([[607.5931, 0, 323.4628], [0, 607.5750, 243.2553], [0, 0, 1]])


@pytest.fixture
def cam_file(tmp_path: Path) -> Path:
    path = tmp_path / "cam.yaml"
    save_opencv_yaml(CameraModel(K, np.zeros(5), 640, 480), path)
    return path


def run_error(argv: list[str], capsys) -> str:
    """Run the CLI; it must fail with exit code 2 and exactly one line on stderr."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("picker: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def test_folder_with_no_images(tmp_path: Path, capsys) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no images here")
    msg = run_error(["calibrate", "camera", "--images", str(tmp_path / "empty")], capsys)
    assert "no images" in msg and "empty" in msg
    msg = run_error(["calibrate", "camera", "--images", str(tmp_path / "missing")], capsys)
    assert "not a folder" in msg


def test_unreadable_images_are_listed_and_too_few_refused(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "imgs"
    write_set(rendered_set("chessboard"), folder, limit=3)
    (folder / "broken.png").write_bytes(b"not a png at all")
    assert main(["calibrate", "camera", "--images", str(folder), "--quiet"]) == 2
    cap = capsys.readouterr()
    assert "broken.png" in cap.out and "unreadable" in cap.out  # the per-image listing
    assert cap.out.count("too few usable views") == 3
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "only 3 usable views of 4 images" in err[0]
    assert "nothing written" in err[0]


def _subset(d: Path, folder: Path, n: int) -> Path:
    folder.mkdir()
    for i in range(1, n + 1):
        shutil.copy(d / f"img{i}.png", folder)
        shutil.copy(d / f"rPe{i}.yaml", folder)
    return folder


def test_pattern_size_that_never_matches(refdata: Path, tmp_path: Path, capsys) -> None:
    d = _subset(refdata / "visp-eye-in-hand", tmp_path / "d", 2)
    msg = run_error(["calibrate", "camera", "--images", str(d), "--size", "7x7", "--quiet"], capsys)
    assert "found in none of the 2 images" in msg and "--size" in msg


def test_images_of_another_size_than_the_calibration(
    tmp_path: Path, cam_file: Path, capsys
) -> None:
    folder = tmp_path / "small"
    folder.mkdir()
    for i, v in enumerate(rendered_set("chessboard").views[:3]):
        cv2.imwrite(str(folder / f"img{i + 1}.png"), cv2.resize(v.image, (320, 240)))
    msg = run_error(
        [
            "calibrate",
            "check",
            "--calibration",
            str(cam_file),
            "--images",
            str(folder),
            "--out",
            str(tmp_path / "chk"),
            "--quiet",
        ],
        capsys,
    )
    assert "320x240" in msg and "640x480" in msg
    poses = tmp_path / "poses"
    poses.mkdir()
    for i in range(1, 4):
        (poses / f"rPe{i}.yaml").write_text("data: [0, 0, 0, 0, 0, 0]\n")
    msg = run_error(
        [
            "calibrate",
            "hand-eye",
            "--images",
            str(folder),
            "--poses",
            str(poses),
            "--calibration",
            str(cam_file),
            "--quiet",
        ],
        capsys,
    )
    assert "640x480" in msg and "320x240" in msg


def test_fewer_poses_than_images_and_unpaired(
    refdata: Path, tmp_path: Path, cam_file: Path, capsys
) -> None:
    d = refdata / "visp-eye-in-hand"
    few = tmp_path / "few"
    few.mkdir()
    shutil.copy(d / "rPe1.yaml", few)
    base = ["calibrate", "hand-eye", "--images", str(d), "--calibration", str(cam_file), "--quiet"]
    msg = run_error([*base, "--poses", str(few)], capsys)
    assert "fewer poses (1) than images (8)" in msg
    odd = tmp_path / "odd"
    odd.mkdir()
    for i in range(1, 8):
        shutil.copy(d / f"rPe{i}.yaml", odd)
    shutil.copy(d / "rPe8.yaml", odd / "rPe9.yaml")
    msg = run_error([*base, "--poses", str(odd)], capsys)
    assert "img8.png" in msg and "rPe9.yaml" in msg


def test_wrong_board_for_hand_eye(refdata: Path, tmp_path: Path, cam_file: Path, capsys) -> None:
    d = _subset(refdata / "visp-eye-in-hand", tmp_path / "d", 4)
    msg = run_error(
        [
            "calibrate",
            "hand-eye",
            "--images",
            str(d),
            "--poses",
            str(d),
            "--calibration",
            str(cam_file),
            "--size",
            "5x4",
            "--square",
            "0.0236",
            "--quiet",
        ],
        capsys,
    )
    assert "--size" in msg


def test_hand_eye_on_images_without_the_board_names_size(
    refdata: Path, tmp_path: Path, cam_file: Path, capsys
) -> None:
    """No image shows the board: the error says what to check (before: 'needs at least 3
    views, got 0', which names nothing the user can change)."""
    import cv2

    d = _subset(refdata / "visp-eye-in-hand", tmp_path / "d", 4)
    for img in d.glob("img*.png"):
        cv2.imwrite(str(img), np.full((480, 640), 128, np.uint8))  # a blank wall
    msg = run_error(
        ["calibrate", "hand-eye", "--images", str(d), "--poses", str(d),
         "--calibration", str(cam_file), "--quiet"],
        capsys,
    )  # fmt: skip
    assert "no board found in any of its 4 images" in msg and "--size" in msg


def test_camera_device_that_does_not_open(capsys) -> None:
    # No webcam on the test machines: index 37 never opens here, nor on a desk with one.
    msg = run_error(["camera", "check", "--device", "37"], capsys)
    assert "camera device 37 does not open" in msg
    msg = run_error(["calibrate", "camera", "--live", "--device", "37", "--quiet"], capsys)
    assert "camera device 37" in msg
