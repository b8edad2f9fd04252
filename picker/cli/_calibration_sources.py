"""Where calibration views come from: a folder, the simulated arm, or a live camera (and arm).

Wiring only: it builds the backends (which the calibration library must not import) and
hands their frames and joint readings to :mod:`picker.calibration.capture`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from picker.calibration.boards import Board
from picker.calibration.capture import (
    KeptView,
    ViewSelector,
    board_in_camera,
    capture_with_arm,
    plan_views,
)
from picker.errors import PickerError

#: The board the simulator lays on the table when none is given (fits the view at 0.26 m).
SIM_CHESSBOARD = (9, 6, 0.018)
SIM_CHARUCO = (9, 7, 0.018, 0.0135)


@dataclass
class SimSession:
    """What a simulated capture produced, and the simulator's truth to compare with."""

    views: list[KeptView]
    true_camera: object  # CameraModel
    T_parent_camera: np.ndarray  # the sim arm's true camera mount
    parent: str
    fk_parent: Callable[[np.ndarray], np.ndarray]  # q -> T_base_parent


def sim_capture(
    board: Board,
    *,
    wanted: int,
    seed: int = 1,
    arm: str | None = None,
    min_distance: float = 0.15,
    spread: tuple[float, ...] | float = (0.5, 0.3, 0.3, 0.5),
    log: Callable[[str], None] | None = None,
    save_to: Path | None = None,
) -> SimSession:
    """Move the simulated arm's wrist camera over a board on the table and keep good views.

    The arm visits configurations from :func:`plan_views` (chosen for varied views of the
    whole board); each frame goes through the same :class:`ViewSelector` as a live camera.
    Joint readings (encoder-quantised) come with each kept view as ``extra["q"]``;
    ``save_to``: each kept frame is written there as it is kept (:func:`frame_saver`).
    """
    from picker.geometry import inv_T
    from picker.paths import data_path
    from picker.poses import camera_down, reach_camera_pose
    from picker.rigs.open import open_sim_rig
    from picker.rigs.spec import RigSpec
    from picker.sim.boards import place_board

    sm = data_path("hardware", f"{arm}.toml") if arm else None  # None: the scene's arm
    rig = open_sim_rig(RigSpec(path=None, servo_map=sm), seed)
    prop = place_board(rig.world, board, (0.20, 0.0))
    model = rig.model
    T_wb = rig.world.T_world_base
    q_c = reach_camera_pose(model, camera_down(0.20, 0.0, 0.26), T_wb, rig.q_survey)
    predict = board_in_camera(T_wb, lambda q: model.fk(q, "camera"), prop.corners_world())
    spread_a = np.resize(np.asarray(spread, float), model.nq)
    qs = plan_views(
        predict,
        q_c,
        model.lower,
        model.upper,
        rig.camera.model,
        spread=spread_a,
        n_candidates=40 * wanted,
        n_views=3 * wanted,
        min_visible=1.0 if board.kind == "chessboard" else 0.6,
        seed=seed,
    )
    if not qs:
        cam = rig.camera.model
        raise PickerError(
            f"no pose of the simulated arm sees the whole {board.describe()} board (it is "
            f"{_board_width_m(board):.2f} m across; the camera sees "
            f"{0.26 * cam.width / cam.fx:.2f} x {0.26 * cam.height / cam.fy:.2f} m from "
            "0.26 m above it): a smaller --size or --square"
        )

    def move(q: np.ndarray) -> np.ndarray:
        rig.arm.move_to(q, timeout=10.0)
        rig.clock.sleep(0.3)  # let the shafts' lag settle below the encoder's resolution
        return rig.arm.read_positions()

    selector = ViewSelector(
        board, wanted=wanted, min_distance=min_distance, on_keep=frame_saver(save_to)
    )

    def progress(i: int, kept: bool, why: str) -> None:
        if log is not None:
            log(f"sim view {i:3d}: {why:<40.40} {selector.status_line()}")

    kept = capture_with_arm(selector, qs, move, lambda: rig.camera.read().image, progress=progress)
    parent = model.mount_parent("camera")
    q0 = np.zeros(model.nq)
    T_pc = inv_T(model.fk(q0, parent)) @ model.fk(q0, "camera")
    return SimSession(kept, rig.camera.model, T_pc, parent, lambda q: model.fk(q, parent))


def _board_width_m(board: Board) -> float:
    x0, y0, x1, y1 = board.extent()
    return max(x1 - x0, y1 - y0)


def live_capture(
    board: Board,
    device: str,
    *,
    wanted: int,
    log: Callable[[str], None],
    timeout_s: float = 600,
    save_to: Path | None = None,
) -> list[KeptView]:
    """Read a live camera until the selector has ``wanted`` views (move the board around).

    Progress goes to ``log`` as ROS's camera_calibration shows it (X, Y, Size, Skew bars and
    views kept / wanted), once per second. A video file or image folder (a recorded session)
    is read frame by frame to its end. ``save_to``: each kept frame is written there as it
    is kept, so Ctrl-C during the capture loses none of them.
    """
    import time

    from picker.hardware.opencv_camera import CameraEndOfStream, OpenCVCamera

    selector = ViewSelector(board, wanted=wanted, on_keep=frame_saver(save_to))
    # A recorded session (video file, image folder) is read frame by frame, not in real time.
    with OpenCVCamera(device, realtime=False) as cam:
        t0 = last = time.monotonic()
        while not selector.done:
            try:
                frame = cam.read()
            except CameraEndOfStream:
                log(f"end of {device}: {len(selector.kept)} views kept of {wanted} wanted")
                break
            kept, why = selector.offer(frame.image, f"live{frame.index:05d}")
            now = time.monotonic()
            if kept or now - last > 1.0:
                log(f"{why:<40.40} {selector.status_line()}")
                last = now
            if now - t0 > timeout_s:
                raise PickerError(
                    f"live capture: only {len(selector.kept)} of {wanted} views after "
                    f"{timeout_s:.0f} s"
                )
    return selector.kept


def live_arm_views(
    board: Board, device: str, open_arm: Callable[[], Any], log: Callable[[str], None]
) -> tuple[list[KeptView], Callable[[np.ndarray], np.ndarray], str]:
    """Hand-guided hand-eye capture on the real arm: torque off, Enter records a view.

    Args:
        open_arm: opens the real arm (``picker.cli.hw.open_arm``), a context manager.

    Returns the views (``extra["q"]`` joint readings), ``q -> T_base_parent`` and the parent
    link's name.
    """
    from picker.hardware.opencv_camera import OpenCVCamera
    from picker.kinematics import ArmModel

    selector = ViewSelector(board, wanted=10**6, min_distance=0.0)
    with OpenCVCamera(device, realtime=False) as cam, open_arm() as arm:
        sm = arm.servo_map
        model = ArmModel(sm.urdf, sm.joint_names)
        parent = model.mount_parent("camera")
        arm.disable()
        log("torque off: move the arm by hand (or with `picker hw jog`) between views")
        while True:
            answer = input("Enter records a view, q then Enter finishes: ").strip().lower()
            if answer == "q":
                break
            q = arm.read_positions()
            kept, why = selector.offer(cam.read().image, f"arm{len(selector.kept):03d}", q=q)
            log(f"{why}; {len(selector.kept)} views")
    return selector.kept, (lambda q: model.fk(q, parent)), parent


def frame_saver(folder: Path | None) -> Callable[[KeptView], None] | None:
    """A :class:`ViewSelector` ``on_keep`` that writes each kept frame to ``folder`` as
    ``<name>.png`` (atomically) the moment it is kept; None for no folder."""
    if folder is None:
        return None
    from picker.fileio import atomic_write_bytes

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)

    def save(view: KeptView) -> None:
        ok, buf = cv2.imencode(".png", view.image)
        if not ok:
            raise PickerError(f"{folder}: cannot encode {view.record.name} as PNG")
        atomic_write_bytes(folder / f"{view.record.name}.png", buf.tobytes())

    return save


def stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
