"""Hostile probes of the calibrate and camera commands: units off by a thousand, outputs
that land on inputs, counts that can never work, and a board too big to see. Each is one
line and exit 2 before any capture, and nothing is written."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from picker.calibration.boards import Board, BoardError
from picker.camera import save_opencv_yaml, sim_camera
from picker.cli import main


def run_error(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("picker: error: "), err
    return err[0]


@pytest.fixture
def frames(tmp_path: Path) -> Path:
    """A folder of two plain frames (a recorded session or an image folder)."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(2):
        cv2.imwrite(str(folder / f"frame{i:03d}.png"), np.full((480, 640, 3), 90 + i, np.uint8))
    return folder


@pytest.mark.parametrize("square", [25.0, 18.0, 0.0001])
def test_square_in_other_units_is_refused(square: float) -> None:
    with pytest.raises(BoardError, match="sizes are in metres, a 25 mm square is 0.025"):
        Board.chessboard(9, 6, square)


def test_cli_square_in_millimetres(frames: Path, capsys) -> None:
    msg = run_error(["calibrate", "camera", "--images", str(frames), "--square", "25"], capsys)
    assert "square size 25 m" in msg and "0.025" in msg


def test_check_figures_into_the_images_folder_are_refused(
    frames: Path, tmp_path: Path, capsys
) -> None:
    cam = tmp_path / "cam.yaml"
    save_opencv_yaml(sim_camera(), cam)
    argv = ["calibrate", "check", "--calibration", str(cam), "--images", str(frames)]
    msg = run_error([*argv, "--out", str(frames)], capsys)
    assert "--out" in msg and "--images" in msg
    assert sorted(p.name for p in frames.iterdir()) == ["frame000.png", "frame001.png"]


def test_saved_frames_into_the_recorded_session_are_refused(frames: Path, capsys) -> None:
    argv = ["calibrate", "camera", "--live", "--device", str(frames)]
    msg = run_error([*argv, "--save-images", str(frames)], capsys)
    assert "--save-images" in msg and "--device" in msg


def test_save_images_without_a_capture_is_refused(frames: Path, tmp_path: Path, capsys) -> None:
    argv = ["calibrate", "camera", "--images", str(frames), "--save-images", str(tmp_path / "s")]
    assert "--live or --sim" in run_error(argv, capsys)


def test_mount_over_the_camera_file_is_refused(frames: Path, tmp_path: Path, capsys) -> None:
    cam = tmp_path / "cam.yaml"
    save_opencv_yaml(sim_camera(), cam)
    before = cam.read_bytes()
    argv = ["calibrate", "hand-eye", "--images", str(frames), "--poses", str(frames)]
    msg = run_error([*argv, "--calibration", str(cam), "--out", str(cam)], capsys)
    assert "--calibration" in msg
    assert cam.read_bytes() == before and not cam.with_suffix(".yaml.bak").exists()


def test_mount_among_the_pose_files_is_refused(frames: Path, tmp_path: Path, capsys) -> None:
    cam = tmp_path / "cam.yaml"
    save_opencv_yaml(sim_camera(), cam)
    argv = ["calibrate", "hand-eye", "--images", str(frames), "--poses", str(frames)]
    msg = run_error([*argv, "--calibration", str(cam), "--out", str(frames / "m1.yaml")], capsys)
    assert "--poses" in msg or "--images" in msg


def test_camera_check_snapshot_over_a_recorded_frame(frames: Path, capsys) -> None:
    before = (frames / "frame000.png").read_bytes()
    argv = ["camera", "check", "--device", str(frames), "--seconds", "0.2"]
    msg = run_error([*argv, "--snapshot", str(frames / "frame000.png")], capsys)
    assert "--snapshot" in msg and "--device" in msg
    assert (frames / "frame000.png").read_bytes() == before


def test_camera_check_snapshot_must_be_png(frames: Path, tmp_path: Path, capsys) -> None:
    argv = ["camera", "check", "--device", str(frames), "--seconds", "0.2"]
    msg = run_error([*argv, "--snapshot", str(tmp_path / "shot.jpg")], capsys)
    assert "expected a .png file name" in msg
    assert not (tmp_path / "shot.jpg").exists()


def test_min_views_beyond_the_views_is_refused_before_capture(frames: Path, capsys) -> None:
    argv = ["calibrate", "camera", "--live", "--device", str(frames), "--views", "5"]
    msg = run_error([*argv, "--min-views", "8"], capsys)
    assert "--min-views 8" in msg and "5 --views" in msg


@pytest.mark.parametrize(
    "argv",
    [
        ["calibrate", "camera", "--sim", "--views", "1000000"],
        ["calibrate", "hand-eye", "--sim", "--views", "1000000"],
        ["camera", "list", "--max-index", "100000"],
    ],
)
def test_counts_that_would_run_for_hours_are_refused(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "expected an integer in 1.." in capsys.readouterr().err


def test_a_board_too_big_for_the_view_says_so(capsys) -> None:
    argv = ["calibrate", "camera", "--sim", "--size", "30x30", "--views", "3", "--min-views", "3"]
    msg = run_error([*argv, "--quiet"], capsys)
    assert "no pose of the simulated arm sees the whole chessboard 30x30" in msg
    assert "0.59 m across" in msg and "smaller --size or --square" in msg


@pytest.mark.parametrize("extra", [["--parent", "flange"], ["--poses", "."]])
def test_images_only_options_with_sim_are_refused_not_ignored(extra: list[str], capsys) -> None:
    msg = run_error(["calibrate", "hand-eye", "--sim", *extra], capsys)
    assert f"{extra[0]} is for --images" in msg


def test_sim_result_over_the_simulators_own_camera_is_refused(capsys) -> None:
    from picker.paths import sim_camera_path

    before = sim_camera_path().read_bytes()
    msg = run_error(["calibrate", "camera", "--sim", "--out", str(sim_camera_path())], capsys)
    assert "the simulator's true camera" in msg
    assert sim_camera_path().read_bytes() == before
