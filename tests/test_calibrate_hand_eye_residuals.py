"""Hand-eye refuses a mount that no real rig could give: random or wrongly paired poses
leave pair residuals of tens of degrees and centimetres; the worst pairs are named and no
mount file is written."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _calib_helpers import rendered_set, write_set

from picker.calibration.hand_eye import (
    MAX_PAIR_MM,
    MAX_PAIR_ROT_DEG,
    HandEyeError,
    board_pose,
    calibrate_hand_eye,
    pose_from_vector,
    pose_to_vector,
)
from picker.camera import save_opencv_yaml, sim_camera
from picker.cli import main


def _poses(sess) -> tuple[list[np.ndarray], list[np.ndarray]]:
    cam = sim_camera()
    T_flange = [sess.fk_parent(v.extra["q"]) for v in sess.views]
    T_board = [board_pose(v.record.detection, cam)[0] for v in sess.views]
    return T_flange, T_board


def test_good_rendered_data_is_far_inside_the_limits() -> None:
    res = calibrate_hand_eye(*_poses(rendered_set("chessboard")), "park")
    # measured: worst pair 0.10 deg / 0.54 mm (chessboard), 0.21 deg / 1.1 mm (ChArUco)
    assert res.pair_rot_deg.max() < MAX_PAIR_ROT_DEG / 10
    assert res.pair_trans_mm.max() < MAX_PAIR_MM / 10


def test_random_poses_are_refused() -> None:
    rng = np.random.default_rng(3)
    T_flange = [
        pose_from_vector(np.r_[rng.uniform(-0.3, 0.3, 3), rng.uniform(-2, 2, 3)]) for _ in range(8)
    ]
    T_board = [
        pose_from_vector(np.r_[rng.uniform(-0.3, 0.3, 3), rng.uniform(-2, 2, 3)]) for _ in range(8)
    ]
    with pytest.raises(HandEyeError, match=r"residual.*view\d-view\d"):
        calibrate_hand_eye(T_flange, T_board, "park")


def test_one_swapped_pair_is_refused_and_named() -> None:
    T_flange, T_board = _poses(rendered_set("chessboard"))
    T_board[3], T_board[7] = T_board[7], T_board[3]
    names = [f"img{i}" for i in range(len(T_board))]
    with pytest.raises(HandEyeError) as e:
        calibrate_hand_eye(T_flange, T_board, "park", names)
    msg = str(e.value)
    assert "img3" in msg and "img7" in msg, msg
    # the views out of line with the rest are named, and only those
    suspects = msg.split("out of line with the rest:")[1]
    assert "img3" in suspects and "img7" in suspects and "img5" not in suspects, msg


def test_cli_with_wrongly_numbered_poses_writes_no_mount(tmp_path: Path, capsys) -> None:
    sess = rendered_set("chessboard")
    images = tmp_path / "images"
    write_set(sess, images, limit=8)
    poses = tmp_path / "poses"
    poses.mkdir()
    rng = np.random.default_rng(1)
    order = rng.permutation(8)  # every image paired with another view's flange pose
    for i, v in enumerate(sess.views[:8]):
        vec = pose_to_vector(sess.fk_parent(sess.views[order[i]].extra["q"]))
        (poses / f"{v.record.name}.yaml").write_text(json.dumps({"data": list(map(float, vec))}))
    cam = tmp_path / "sim.yaml"
    save_opencv_yaml(sim_camera(), cam)
    out = tmp_path / "mount.yaml"
    argv = ["calibrate", "hand-eye", "--images", str(images), "--poses", str(poses)]
    argv += ["--calibration", str(cam), "--size", "9x6", "--square", "0.018", "--quiet"]
    argv += ["--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "residual" in err[0] and "view0" in err[0], err
    assert not out.exists()


def test_limits_are_the_cli_defaults() -> None:
    from picker.cli import build_parser

    args = build_parser().parse_args(["calibrate", "hand-eye", "--sim"])
    assert (args.max_residual_deg, args.max_residual_mm) == (MAX_PAIR_ROT_DEG, MAX_PAIR_MM)


def test_two_files_of_one_number_are_refused() -> None:
    """Two pose files numbered 1 (rPe1.yaml, pose1.yaml) silently kept the last; two images
    numbered 1 were both given the one pose."""
    from picker.calibration.hand_eye import pair_by_number

    with pytest.raises(HandEyeError, match="two pose files are numbered 1: rPe1.yaml and pose1"):
        pair_by_number(["img1.png", "img2.png"], ["rPe1.yaml", "pose1.yaml", "rPe2.yaml"])
    with pytest.raises(HandEyeError, match="two images are numbered 1: img1.png and left1.png"):
        pair_by_number(["img1.png", "left1.png"], ["rPe1.yaml", "rPe2.yaml"])
