"""One-line errors that say what is wrong: a pose file with a NaN names the value (not
"expected 6 finite numbers, got 6"), and a damaged image's decoder messages (libpng) do
not reach the terminal ahead of the command's answer; they become the image's reason."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest
from _calib_helpers import rendered_set, write_set

from picker.calibration.hand_eye import load_pose_file
from picker.camera import save_opencv_yaml, sim_camera
from picker.cli import main
from picker.errors import ConfigError


@pytest.mark.parametrize(
    ("values", "named"),
    [
        ("[0.1, .nan, 0.3, 0, 0, 1.5]", "ty = nan"),
        ("[0.1, 0.2, 0.3, 0, -.inf, 1.5]", "tuy = -inf"),
        ("[0.1, 0.2, 1e400, 0, 0, 1.5]", "tz = inf"),
    ],
)
def test_non_finite_pose_value_is_named(tmp_path: Path, values: str, named: str) -> None:
    path = tmp_path / "rPe1.yaml"
    path.write_text(f"data: {values}\n")
    with pytest.raises(ConfigError) as e:
        load_pose_file(path)
    msg = str(e.value)
    assert named in msg and "got 6" not in msg, msg


def test_wrong_count_is_still_counted(tmp_path: Path) -> None:
    path = tmp_path / "rPe1.yaml"
    path.write_text("data: [1, 2, 3]\n")
    with pytest.raises(ConfigError, match="expected 6 numbers .*got 3"):
        load_pose_file(path)


def _damage(path: Path) -> None:
    """Zero 100 bytes in the middle of the compressed data: libpng complains."""
    data = path.read_bytes()
    mid = len(data) // 2
    path.write_bytes(data[:mid] + bytes(100) + data[mid + 100 :])


def test_damaged_image_gives_no_native_message(tmp_path: Path, capfd) -> None:
    folder = tmp_path / "imgs"
    paths = write_set(rendered_set("chessboard"), folder, limit=2)
    _damage(paths[1])
    assert cv2.imread(str(paths[1])) is None
    capfd.readouterr()  # what that read printed
    argv = ["calibrate", "camera", "--images", str(folder), "--quiet", "--size", "9x6"]
    argv += ["--square", "0.018"]
    assert main(argv) == 2
    cap = capfd.readouterr()
    assert cap.err.strip().splitlines() == [
        "picker: error: only 1 usable views of 2 images; a calibration needs at least 8: "
        "nothing written"
    ]
    assert "libpng error: " in cap.out  # the decoder's word, as the image's reason
    row = next(line for line in cap.out.splitlines() if line.startswith(paths[1].name))
    assert "unreadable (libpng error:" in row


def test_check_damaged_image_gives_no_native_message(tmp_path: Path, capfd) -> None:
    folder = tmp_path / "imgs"
    paths = write_set(rendered_set("chessboard"), folder, limit=2)
    _damage(paths[1])
    cam = tmp_path / "cam.yaml"
    save_opencv_yaml(sim_camera(), cam)
    argv = ["calibrate", "check", "--calibration", str(cam), "--images", str(folder)]
    argv += ["--size", "9x6", "--square", "0.018", "--out", str(tmp_path / "c"), "--quiet"]
    assert main(argv) == 0
    cap = capfd.readouterr()
    assert cap.err == ""
    assert "unreadable (libpng error:" in cap.out


@pytest.mark.parametrize(
    ("values", "hint"),
    [
        ("[100.0, -20.0, 300.0, 0, 0, 1.5]", "translations are in metres"),
        ("[0.1, 0.2, 0.3, 0, 0, 90]", "not degrees"),
    ],
)
def test_pose_in_other_units_is_refused(tmp_path: Path, values: str, hint: str) -> None:
    """A pose exported in mm or degrees (a 1000x or 57x error) is named as such, instead of
    ending as a hand-eye refusal that blames the pairing."""
    path = tmp_path / "rPe1.yaml"
    path.write_text(f"data: {values}\n")
    with pytest.raises(ConfigError, match=hint):
        load_pose_file(path)
