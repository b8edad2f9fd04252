"""Bring-up step *intrinsics*: the lens, from views the arm takes of the board on the table.

Configurations that see the whole board are planned for varied views
(:func:`picker.calibration.capture.plan_views`); each frame goes through the
:class:`~picker.calibration.capture.ViewSelector` (kept only when it differs enough from
those kept, as ROS ``camera_calibration`` does), and its X, Y, Size and Skew bars are
logged. Once the bars reach :data:`MIN_COVERAGE` and enough views are kept, the camera is
calibrated (:func:`picker.calibration.intrinsics.calibrate_intrinsics`) every few views;
the capture stops when the RMS and the focal lengths' standard deviation are good.
On sim/HIL the result is compared with the truth's lens.
"""

from __future__ import annotations

import numpy as np

from picker.bringup.board import BOARD, board_session, move, pose_problem
from picker.bringup.folder import Setup
from picker.bringup.state import StepResult
from picker.calibration.capture import ViewSelector, plan_views
from picker.calibration.intrinsics import (
    IntrinsicsResult,
    ViewRecord,
    calibrate_intrinsics,
    save_result,
)
from picker.camera import CameraModel, load_camera
from picker.errors import PickerError
from picker.paths import sim_camera_path
from picker.sim.truth import true_camera

__all__ = ["MAX_FOCAL_ERROR_PERCENT", "MAX_RMS_PX", "focal_error_percent", "step_intrinsics"]

#: Stop when the RMS reprojection error [px] and each focal length's standard deviation
#: [% of it] are below these, with every coverage bar at least MIN_COVERAGE.
MAX_RMS_PX = 0.3
MAX_FOCAL_STD_PERCENT = 0.13
MIN_COVERAGE = {"X": 0.5, "Y": 0.5, "Size": 0.3, "Skew": 0.25}
MIN_VIEWS, MAX_VIEWS, EVERY = 12, 36, 3
#: The issue's target for the recovered focal length against the truth [%].
MAX_FOCAL_ERROR_PERCENT = 0.3
#: Half-width of the joint perturbations around the view straight above the board [rad].
SPREAD = (0.5, 0.35, 0.35, 0.8)
#: How far inside the image the planned corners must fall [px]. With the lens and mount
#: not yet known a third of the views aimed this near the border miss the board, but 30 px
#: lost the corners' coverage: worn arm seed 1, focal 0.25 % off the truth, not 0.10 %.
MARGIN_PX = 12.0


def _calibrate(selector: ViewSelector, size: tuple[int, int]) -> IntrinsicsResult | None:
    records = [
        ViewRecord(
            k.record.name, detection=k.record.detection, edge_width_px=k.record.edge_width_px
        )
        for k in selector.kept
    ]
    try:
        return calibrate_intrinsics(records, size, BOARD, min_views=MIN_VIEWS)
    except PickerError:
        return None


def _good(r: IntrinsicsResult) -> bool:
    c = r.camera
    std = max(100 * r.std["fx"] / c.fx, 100 * r.std["fy"] / c.fy)
    return r.rms_px <= MAX_RMS_PX and std <= MAX_FOCAL_STD_PERCENT


def _capture(setup: Setup) -> tuple[IntrinsicsResult | None, ViewSelector, float]:
    with board_session(setup) as s:
        rig = s.rig
        model, T_wb = rig.model, s.T_world_base
        qs = plan_views(
            s.predict, s.q_center, model.lower, model.upper, rig.camera_model,
            spread=np.resize(np.asarray(SPREAD), model.nq), n_candidates=40 * MAX_VIEWS,
            n_views=3 * MAX_VIEWS, margin_px=MARGIN_PX, seed=setup.seed,
        )  # fmt: skip
        selector = ViewSelector(BOARD, wanted=MAX_VIEWS, min_distance=0.15)
        size = (rig.camera_model.width, rig.camera_model.height)
        t0, result = rig.clock.now(), None
        for i, q in enumerate(qs):
            if pose_problem(model, q, T_wb):
                continue
            q_read = move(rig, q)
            kept, why = selector.offer(rig.camera.read().image, f"view{i:03d}", q=q_read)
            setup.say(f"    view {i:3d}: {why:<34.34} {selector.status_line()}")
            n = len(selector.kept)
            bars = selector.progress()
            if (
                kept
                and n >= MIN_VIEWS
                and (n - MIN_VIEWS) % EVERY == 0
                and all(bars[k] >= v for k, v in MIN_COVERAGE.items())
            ):
                result = _calibrate(selector, size)
                if result is not None and _good(result):
                    break
            if selector.done:
                break
        if result is None or not _good(result):
            result = _calibrate(selector, size)
        return result, selector, rig.clock.now() - t0


def step_intrinsics(setup: Setup) -> StepResult:
    """Calibrate the camera and write ``camera.yaml`` into the folder."""
    result, selector, rig_s = _capture(setup)
    bars = selector.progress()
    cover = " ".join(f"{k} {v:.2f}" for k, v in bars.items())
    if result is None:
        advice = (
            f"only {len(selector.kept)} usable views (coverage {cover}): is the board at its mark?"
        )
        return StepResult("fail", f"{len(selector.kept)} views, no calibration", advice, {}, rig_s)
    c = result.camera
    save_result(result, setup.path("intrinsics"))
    std = max(100 * result.std["fx"] / c.fx, 100 * result.std["fy"] / c.fy)
    data: dict = {
        "views": len(result.used), "rms_px": result.rms_px, "focal_std_percent": std,
        "coverage": bars, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
        "dist": [float(v) for v in c.dist],
    }  # fmt: skip
    figure = (
        f"RMS {result.rms_px:.3f} px (limit {MAX_RMS_PX}), focal std {std:.3f} % (limit "
        f"{MAX_FOCAL_STD_PERCENT}), {len(result.used)} views, coverage {cover}"
    )
    ok, advice = (
        _good(result),
        "" if _good(result) else "more varied views: raise the board's coverage",
    )
    truth = setup.truth()
    if truth is not None:
        err = focal_error_percent(c, true_camera(truth, load_camera(sim_camera_path())))
        data["focal_error_percent"] = err
        figure += f"; focal length {err:.3f} % off the truth (limit {MAX_FOCAL_ERROR_PERCENT})"
        if err > MAX_FOCAL_ERROR_PERCENT:
            ok, advice = False, "the lens was not recovered: --redo intrinsics (more views)"
    return StepResult("pass" if ok else "fail", figure, advice, data, rig_s)


def focal_error_percent(c: CameraModel, t: CameraModel) -> float:
    """The worse of the two focal lengths' errors against the truth ``t`` [%]."""
    return 100 * max(abs(c.fx - t.fx) / t.fx, abs(c.fy - t.fy) / t.fy)
