"""Bring-up step *verify*: the whole rig file, checked on poses and a block it has not seen.

1. Board reprojection: the arm goes to the hand-eye step's held-out poses; the board,
   where the hand-eye solution put it (its mean pose in the base), is projected through
   the calibrated joints, mount and lens and compared with the corners detected there.
2. A first pick: the rig opened from ``rig.toml`` alone (every file checked, as
   ``picker run --rig`` does) sorts one block of the table into its bin.
"""

from __future__ import annotations

import numpy as np

from picker.bringup.board import BOARD, board_session, move
from picker.bringup.folder import Setup
from picker.bringup.state import StepResult
from picker.calibration.boards import detect
from picker.geometry import inv_T, transform_points
from picker.rigs.open import open_rig

__all__ = ["MAX_REPROJECTION_PX", "first_pick", "reprojection", "step_verify"]

#: The board's corners predicted on held-out poses must fall this close [px, RMS].
MAX_REPROJECTION_PX = 1.5


def reprojection(
    setup: Setup, holdout_q: list[list[float]], T_base_board: np.ndarray
) -> list[float]:
    """RMS [px] of the predicted against the detected board corners on each pose
    (inf where the board is not found)."""
    out = []
    with board_session(setup) as s:
        rig = s.rig
        for q in holdout_q:
            q_read = move(rig, np.asarray(q, float))
            det = detect(BOARD, rig.camera.read().image)
            if det is None:
                out.append(float("inf"))
                continue
            T_cb = inv_T(rig.model.fk(q_read, "camera")) @ T_base_board
            uv = rig.camera_model.project(transform_points(T_cb, det.object_points))
            out.append(float(np.sqrt(np.mean(np.sum((uv - det.corners_px) ** 2, axis=1)))))
    return out


def first_pick(setup: Setup) -> tuple[int, str, float]:
    """One block placed by the rig the rig file describes: (placed, reason, rig s)."""
    from picker.task.config import Table
    from picker.task.launch import make_request, run_task

    rig = open_rig(setup.rig_spec(), setup.seed)
    table = Table.from_scene(rig.scene)  # type: ignore[attr-defined]
    t0 = rig.clock.now()
    result = run_task(rig, table, make_request(table, None, None, 1), setup.detector)
    r = result.report
    why = r.reason or "; ".join(f"{b.name}: {b.reason}" for b in r.blocks if b.outcome == "failed")
    return r.placed, why, rig.clock.now() - t0


def step_verify(setup: Setup, hand_eye: dict, pick: bool = True) -> StepResult:
    """Reprojection on the held-out poses, then (``pick``) one block sorted."""
    T = np.asarray(hand_eye["T_base_board"], float)
    rms = reprojection(setup, hand_eye["holdout_q"], T)
    worst = max(rms) if rms else float("inf")
    figure = (
        f"board reprojection on {len(rms)} unused poses: worst {worst:.2f} px "
        f"(limit {MAX_REPROJECTION_PX})"
    )
    data: dict = {"reprojection_px": rms}
    if worst > MAX_REPROJECTION_PX:
        return StepResult(
            "fail", figure, "the calibration does not hold off its poses: --from joints", data
        )
    rig_s = 0.0
    if pick:
        placed, why, rig_s = first_pick(setup)
        data["first_pick_placed"] = placed
        figure += f"; first pick: {placed} block placed"
        if placed < 1:
            return StepResult(
                "fail", figure, f"the first pick failed ({why}): see bringup.log", data, rig_s
            )
    return StepResult("pass", figure, "", data, rig_s)
