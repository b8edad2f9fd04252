"""Bring-up step *hand-eye*: the camera's mount, from poses the arm takes over the board.

Candidate configurations that see the board (by the controller's model and the lens just
calibrated) are checked for limits and table clearance before any is moved to, then chosen
for rotation variety (farthest-point in flange orientation). The chosen set must turn the
flange by at least :data:`MIN_SPREAD_DEG` and about two axes; :data:`HOLDOUT` of them are
kept out of the solution for the verify step. :func:`picker.calibration.hand_eye.
calibrate_hand_eye` solves; then :func:`picker.calibration.hand_eye_refine.
refine_mount_and_lens` refines the mount and the lens's pinhole together through the arm's
poses (the lens calibration's focal error moved the mount with it), and the refined lens is
written over ``camera.yaml`` (the step's file kept as ``.bak``). A mean pair residual beyond
:data:`MAX_MEAN_DEG` / :data:`MAX_MEAN_MM` is refused, naming the axis the poses turn least
about (add poses that turn about it). On sim/HIL the mount and the lens are compared with
the truth's.
"""

from __future__ import annotations

import numpy as np

from picker.bringup.board import BOARD, board_session, move, pose_problem
from picker.bringup.folder import Setup
from picker.bringup.intrinsics import MAX_FOCAL_ERROR_PERCENT, focal_error_percent
from picker.bringup.state import StepResult
from picker.calibration.boards import detect
from picker.calibration.capture import plan_views
from picker.calibration.hand_eye import (
    HandEyeError,
    board_pose,
    calibrate_hand_eye,
    compare_poses,
    mean_pose,
)
from picker.calibration.hand_eye_refine import RefinedMount, refine_mount_and_lens
from picker.calibration.mount import CameraMount, save_mount
from picker.camera import CameraModel, load_camera, save_opencv_yaml
from picker.geometry import inv_T
from picker.kinematics import ArmModel
from picker.paths import sim_camera_path
from picker.sim.truth import true_arm_model, true_camera

__all__ = ["HOLDOUT", "MIN_SPREAD_DEG", "step_hand_eye"]

VIEWS, HOLDOUT = 14, 3
MIN_SPREAD_DEG = 30.0
MAX_MEAN_DEG, MAX_MEAN_MM = 0.3, 1.5
#: The issue's targets for the recovered mount against the truth [mm, deg].
MAX_MOUNT_MM, MAX_MOUNT_DEG = 1.0, 0.3
#: Joint perturbations around the view above the board [rad], configurations drawn, and
#: how far inside the image the board must be predicted [px] (the mount is not known yet).
#: At (0.7, 0.45, 0.45, 0.8) random truth seed 11's poses turned only 29.8 deg.
SPREAD = (0.8, 0.5, 0.5, 1.0)
CANDIDATES = 1000
MARGIN_PX = 30.0


def _rotvec(R: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(R)[0].ravel()


def choose_poses(
    model: ArmModel, parent: str, qs: list[np.ndarray], T_wb: np.ndarray, n: int
) -> list[np.ndarray]:
    """``n`` of the safe configurations ``qs``, farthest-point in flange rotation."""
    safe = [q for q in qs if not pose_problem(model, q, T_wb)]
    if not safe:
        return []
    R = [model.fk(q, parent)[:3, :3] for q in safe]
    chosen = [0]
    d = np.array([np.linalg.norm(_rotvec(R[0].T @ r)) for r in R])
    while len(chosen) < min(n, len(safe)):
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, [np.linalg.norm(_rotvec(R[k].T @ r)) for r in R])
    return [safe[k] for k in chosen]


def rotation_spread(T_flange: list[np.ndarray]) -> tuple[float, np.ndarray, np.ndarray]:
    """(largest angle between two flange orientations [deg], singular values of the
    relative rotation vectors [rad], the flange axis the poses turn least about)."""
    rel = np.array([_rotvec(T_flange[0][:3, :3].T @ T[:3, :3]) for T in T_flange[1:]])
    spread = max(
        np.degrees(np.linalg.norm(_rotvec(a[:3, :3].T @ b[:3, :3])))
        for a in T_flange
        for b in T_flange
    )
    _, s, Vt = np.linalg.svd(rel)
    return float(spread), s, Vt[-1]


def _capture(setup: Setup, camera: CameraModel) -> tuple[list, list, list, list, list, str, float]:
    with board_session(setup) as s:
        rig = s.rig
        model, T_wb = rig.model, s.T_world_base
        parent = model.mount_parent("camera")
        qs = plan_views(
            s.predict, s.q_center, model.lower, model.upper, camera,
            spread=np.resize(np.asarray(SPREAD), model.nq), n_candidates=CANDIDATES,
            n_views=CANDIDATES // 3, margin_px=MARGIN_PX, seed=setup.seed + 1,
        )  # fmt: skip
        poses = choose_poses(model, parent, qs, T_wb, VIEWS + HOLDOUT)
        names, T_flange, T_board, dets, q_used = [], [], [], [], []
        t0 = rig.clock.now()
        for i, q in enumerate(poses):
            q_read = move(rig, q)
            det = detect(BOARD, rig.camera.read().image)
            if det is None:
                setup.say(f"    pose {i:2d}: board not found")
                continue
            T, rms = board_pose(det, camera)
            names.append(f"pose{i:02d}")
            T_flange.append(model.fk(q_read, parent))
            T_board.append(T)
            dets.append(det)
            q_used.append([float(v) for v in q_read])
            setup.say(f"    pose {i:2d}: board at {1000 * T[2, 3]:.0f} mm, PnP RMS {rms:.2f} px")
        return names, T_flange, T_board, dets, q_used, parent, rig.clock.now() - t0


def step_hand_eye(setup: Setup) -> StepResult:
    """Solve the mount and write ``camera_mount.yaml`` into the folder."""
    camera = load_camera(setup.path("intrinsics"))
    names, T_flange, T_board, dets, q_used, parent, rig_s = _capture(setup, camera)
    n = len(names) - HOLDOUT
    if n < 3:
        return StepResult(
            "fail", f"{len(names)} poses saw the board", "is the board at its mark?", {}, rig_s
        )
    spread, sv, axis = rotation_spread(T_flange[:n])
    data: dict = {"poses": n, "spread_deg": spread, "holdout_q": q_used[n:]}
    which = "xyz"[int(np.argmax(np.abs(axis)))]
    add = f"add poses that turn the {parent} about its {which} axis"
    if spread < MIN_SPREAD_DEG or sv[1] < 0.05:
        figure = (
            f"{n} poses spread over {spread:.1f} deg (at least {MIN_SPREAD_DEG:g}, about two axes)"
        )
        return StepResult("fail", figure, add, data, rig_s)
    try:
        fit = _refined(T_flange[:n], T_board[:n], dets[:n], camera)
        T_board = [board_pose(d, fit.camera)[0] for d in dets]  # through the refined lens
        r = calibrate_hand_eye(T_flange[:n], T_board[:n], "park", names[:n])
    except HandEyeError as e:
        return StepResult("fail", "refused", f"{e}; {add}", data, rig_s)
    r.T_flange_camera = fit.T_flange_camera
    data.update(
        lens_fx=fit.camera.fx, lens_fy=fit.camera.fy, lens_cx=fit.camera.cx,
        lens_cy=fit.camera.cy, refine_rms_px=fit.rms_px, refine_rms_px_start=fit.rms_px_start,
    )  # fmt: skip
    mean_deg, mean_mm = float(r.pair_rot_deg.mean()), float(r.pair_trans_mm.mean())
    figure = (
        f"{n} poses over {spread:.0f} deg; mean pair residual {mean_deg:.3f} deg {mean_mm:.2f} mm "
        f"(limits {MAX_MEAN_DEG}, {MAX_MEAN_MM})"
    )
    data.update(
        residual_deg=mean_deg, residual_mm=mean_mm,
        T_base_board=fit.T_base_board.tolist(), T_flange_camera=r.T_flange_camera.tolist(),
    )  # fmt: skip
    ok, advice = True, ""
    if mean_deg > MAX_MEAN_DEG or mean_mm > MAX_MEAN_MM:
        worst = names[int(np.argmax(r.board_trans_mm))]
        ok, advice = False, f"the poses explain the mount poorly (worst {worst}): {add}"
    figure += f"; lens and mount refined: corners RMS {fit.rms_px_start:.3f} -> {fit.rms_px:.3f} px"
    truth = setup.truth()
    if truth is not None:
        mm, deg = _against_truth(setup, truth, parent, r.T_flange_camera)
        focal = focal_error_percent(fit.camera, true_camera(truth, load_camera(sim_camera_path())))
        data.update(mount_error_mm=mm, mount_error_deg=deg, focal_error_percent=focal)
        figure += (
            f"; {mm:.2f} mm {deg:.3f} deg off the truth (limits {MAX_MOUNT_MM}, {MAX_MOUNT_DEG}),"
            f" focal length {focal:.3f} % (limit {MAX_FOCAL_ERROR_PERCENT})"
        )
        if ok and (mm > MAX_MOUNT_MM or deg > MAX_MOUNT_DEG):
            ok, advice = False, f"the mount was not recovered: {add}"
    if ok:
        comment = (
            f"picker bringup hand-eye: fx, fy, cx, cy refined with the camera mount through "
            f"{n} arm poses (corners RMS {fit.rms_px:.3f} px); the lens step's file is the .bak"
        )
        save_opencv_yaml(fit.camera, setup.path("intrinsics"), comment, backup=True)
        info = {"method": r.method, "residual_deg": mean_deg, "residual_mm": mean_mm, "views": n}
        mount = CameraMount(parent, r.T_flange_camera, "camera", info)
        save_mount(mount, setup.path("mount"), comment="picker bringup: camera mount (hand-eye)")
    return StepResult("pass" if ok else "fail", figure, advice, data, rig_s)


def _refined(T_flange: list, T_board: list, dets: list, camera: CameraModel) -> RefinedMount:
    """The closed-form mount (no residual limit: the lens may still be off), then mount,
    board and pinhole refined together through the arm's poses."""
    X0 = calibrate_hand_eye(
        T_flange, T_board, "park", max_pair_deg=np.inf, max_pair_mm=np.inf
    ).T_flange_camera
    B0 = mean_pose([Tf @ X0 @ Tc for Tf, Tc in zip(T_flange, T_board, strict=True)])
    return refine_mount_and_lens(T_flange, dets, camera, X0, B0)


def _against_truth(setup: Setup, truth, parent: str, X: np.ndarray) -> tuple[float, float]:
    sm = setup.drawing_map()
    true = true_arm_model(truth, ArmModel(sm.urdf, sm.joint_names))
    q0 = np.zeros(true.nq)
    T_true = inv_T(true.fk(q0, parent)) @ true.fk(q0, "camera")
    return compare_poses(X, T_true)
