"""Bring-up step *hand-eye*: the camera's mount, from poses the arm takes over the board.

Candidate configurations that see the board (by the controller's model and the lens just
calibrated) are checked for limits and table clearance before any is moved to, then chosen
for rotation variety (farthest-point in flange orientation). The chosen set must turn the
flange by at least :data:`MIN_SPREAD_DEG` and about two axes; :data:`HOLDOUT` of them are
kept out of the solution for the verify step. :func:`picker.calibration.hand_eye.
calibrate_hand_eye` solves; a mean pair residual beyond :data:`MAX_MEAN_DEG` /
:data:`MAX_MEAN_MM` is refused, naming the axis the poses turn least about (add poses that
turn about it). On sim/HIL the mount is compared with the truth's.
"""

from __future__ import annotations

import numpy as np

from picker.bringup.board import BOARD, board_session, move, pose_problem
from picker.bringup.folder import Setup
from picker.bringup.state import StepResult
from picker.calibration.boards import detect
from picker.calibration.capture import plan_views
from picker.calibration.hand_eye import HandEyeError, board_pose, calibrate_hand_eye, compare_poses
from picker.calibration.mount import CameraMount, save_mount
from picker.camera import CameraModel, load_camera
from picker.geometry import inv_T
from picker.kinematics import ArmModel
from picker.sim.truth import true_arm_model

__all__ = ["HOLDOUT", "MIN_SPREAD_DEG", "step_hand_eye"]

VIEWS, HOLDOUT = 14, 3
MIN_SPREAD_DEG = 30.0
MAX_MEAN_DEG, MAX_MEAN_MM = 0.3, 1.5
#: The issue's targets for the recovered mount against the truth [mm, deg].
MAX_MOUNT_MM, MAX_MOUNT_DEG = 1.0, 0.3
#: Joint perturbations around the view above the board [rad], configurations drawn, and
#: how far inside the image the board must be predicted [px] (the mount is not known yet).
SPREAD = (0.7, 0.45, 0.45, 0.8)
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


def _capture(setup: Setup, camera: CameraModel) -> tuple[list, list, list, list, str, float]:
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
        names, T_flange, T_board, q_used = [], [], [], []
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
            q_used.append([float(v) for v in q_read])
            setup.say(f"    pose {i:2d}: board at {1000 * T[2, 3]:.0f} mm, PnP RMS {rms:.2f} px")
        return names, T_flange, T_board, q_used, parent, rig.clock.now() - t0


def step_hand_eye(setup: Setup) -> StepResult:
    """Solve the mount and write ``camera_mount.yaml`` into the folder."""
    camera = load_camera(setup.path("intrinsics"))
    names, T_flange, T_board, q_used, parent, rig_s = _capture(setup, camera)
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
        r = calibrate_hand_eye(T_flange[:n], T_board[:n], "park", names[:n])
    except HandEyeError as e:
        return StepResult("fail", "refused", f"{e}; {add}", data, rig_s)
    mean_deg, mean_mm = float(r.pair_rot_deg.mean()), float(r.pair_trans_mm.mean())
    figure = (
        f"{n} poses over {spread:.0f} deg; mean pair residual {mean_deg:.3f} deg {mean_mm:.2f} mm "
        f"(limits {MAX_MEAN_DEG}, {MAX_MEAN_MM})"
    )
    boards = [Tf @ r.T_flange_camera @ Tc for Tf, Tc in zip(T_flange[:n], T_board[:n], strict=True)]
    data.update(
        residual_deg=mean_deg, residual_mm=mean_mm,
        T_base_board=_mean_pose(boards).tolist(), T_flange_camera=r.T_flange_camera.tolist(),
    )  # fmt: skip
    ok, advice = True, ""
    if mean_deg > MAX_MEAN_DEG or mean_mm > MAX_MEAN_MM:
        worst = names[int(np.argmax(r.board_trans_mm))]
        ok, advice = False, f"the poses explain the mount poorly (worst {worst}): {add}"
    truth = setup.truth()
    if truth is not None:
        mm, deg = _against_truth(setup, truth, parent, r.T_flange_camera)
        data.update(mount_error_mm=mm, mount_error_deg=deg)
        figure += (
            f"; {mm:.2f} mm {deg:.3f} deg off the truth (limits {MAX_MOUNT_MM}, {MAX_MOUNT_DEG})"
        )
        if ok and (mm > MAX_MOUNT_MM or deg > MAX_MOUNT_DEG):
            ok, advice = False, f"the mount was not recovered: {add}"
    if ok:
        info = {"method": r.method, "residual_deg": mean_deg, "residual_mm": mean_mm, "views": n}
        mount = CameraMount(parent, r.T_flange_camera, "camera", info)
        save_mount(mount, setup.path("mount"), comment="picker bringup: camera mount (hand-eye)")
    return StepResult("pass" if ok else "fail", figure, advice, data, rig_s)


def _mean_pose(Ts: list[np.ndarray]) -> np.ndarray:
    from picker.calibration.hand_eye import _mean_pose as mean  # the solver's own board mean

    return mean(Ts)


def _against_truth(setup: Setup, truth, parent: str, X: np.ndarray) -> tuple[float, float]:
    sm = setup.drawing_map()
    true = true_arm_model(truth, ArmModel(sm.urdf, sm.joint_names))
    q0 = np.zeros(true.nq)
    T_true = inv_T(true.fk(q0, parent)) @ true.fk(q0, "camera")
    return compare_poses(X, T_true)
