"""Plain-text reports of intrinsic and hand-eye calibrations, as the CLI prints them."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from picker.calibration.hand_eye import HandEyeResult
from picker.calibration.intrinsics import IntrinsicsResult, ViewRecord

__all__ = ["format_hand_eye", "format_intrinsics", "format_views"]

_DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")


def _f(v: float, fmt: str) -> str:
    return "-" if v is None or not math.isfinite(v) else format(v, fmt)


def format_views(views: Sequence[ViewRecord]) -> str:
    """One line per image: used or rejected and why, detector, corners, blur, RMS."""
    w = max([len(v.name) for v in views] + [5])
    lines = [f"{'image':<{w}}  status    detector  corners  edge px  RMS px  note"]
    for v in views:
        det = v.detection
        lines.append(
            f"{v.name:<{w}}  {'used' if v.used else 'rejected':<8}  "
            f"{det.method if det else '-':<8}  {len(det.ids) if det else '-':>7}  "
            f"{_f(v.edge_width_px, '7.1f'):>7}  {_f(v.rms_px, '6.3f'):>6}  {v.reason}"
        )
    return "\n".join(lines)


def format_intrinsics(result: IntrinsicsResult) -> str:
    """The full intrinsics report: every image, RMS, parameters with 1-sigma, coverage."""
    c, s = result.camera, result.std
    model = "8 (rational: k1 k2 p1 p2 k3 k4 k5 k6)" if c.rational else "5 (k1 k2 p1 p2 k3)"
    n_used, n_all = len(result.used), len(result.views)
    lines = [
        f"Intrinsics from {result.board.describe()}; {c.width}x{c.height}; distortion model "
        f"{model}",
        f"images: {n_all}, used {n_used}, rejected {n_all - n_used}",
        "",
        format_views(result.views),
        "",
        f"overall RMS reprojection error {result.rms_px:.4f} px over {n_used} views "
        f"({sum(v.detection.ids.size for v in result.used if v.detection is not None)} corners)",
    ]
    rms = np.array([v.rms_px for v in result.used])
    lines.append(
        f"per-view RMS: median {np.median(rms):.4f}, min {rms.min():.4f}, max {rms.max():.4f} px"
    )
    lines.append("parameters (+- one standard deviation):")
    for name, val in (("fx", c.fx), ("fy", c.fy), ("cx", c.cx), ("cy", c.cy)):
        lines.append(f"  {name:<3} {val:12.4f} +- {s.get(name, math.nan):.4f} px")
    for name, val in zip(_DIST_NAMES, c.dist, strict=False):
        lines.append(f"  {name:<3} {val:12.6f} +- {s.get(name, math.nan):.6f}")
    cov = result.coverage
    lines.append(
        f"coverage: {100 * cov['area']:.0f} % of the image lies inside some view's corners; "
        f"corners by region (% of all, 3x3, top row first; {cov['regions_hit']}/9 regions hit):"
    )
    for row in cov["regions"]:
        lines.append("  " + " ".join(f"{100 * v:6.1f}" for v in row))
    return "\n".join(lines)


def format_hand_eye(
    result: HandEyeResult, reference: np.ndarray | None = None, reference_name: str = ""
) -> str:
    """The hand-eye report: the mount, pair residuals, board consistency, per-view PnP RMS."""
    from picker.calibration.hand_eye import compare_poses, pose_to_vector

    v = pose_to_vector(result.T_flange_camera)
    lines = [
        f"Hand-eye (eye-in-hand, {result.method}) from {len(result.names)} views, "
        f"{result.pair_rot_deg.size} pose pairs",
        "flange -> camera (T_flange_camera):",
        "  translation [m]      " + " ".join(f"{x:+.5f}" for x in v[:3]),
        "  rotation theta-u [rad] " + " ".join(f"{x:+.5f}" for x in v[3:]),
        f"  rotation angle {np.degrees(np.linalg.norm(v[3:])):.3f} deg",
        f"residuals over all pairs (AX vs XB): rotation mean {result.pair_rot_deg.mean():.3f} "
        f"max {result.pair_rot_deg.max():.3f} deg; translation mean "
        f"{result.pair_trans_mm.mean():.2f} max {result.pair_trans_mm.max():.2f} mm",
        f"board pose in the base, spread over views: rotation mean "
        f"{result.board_rot_deg.mean():.3f} deg, translation mean "
        f"{result.board_trans_mm.mean():.2f} mm",
    ]
    if result.pnp_rms_px:
        lines.append("per view: board-pose reprojection RMS [px]")
        for name, r, bt in zip(result.names, result.pnp_rms_px, result.board_trans_mm, strict=True):
            lines.append(f"  {name:<16} {r:7.3f}   board off the mean by {bt:6.2f} mm")
    if reference is not None:
        mm, deg = compare_poses(result.T_flange_camera, reference)
        lines.append(f"against {reference_name or 'the reference'}: {mm:.3f} mm, {deg:.4f} deg")
    return "\n".join(lines)
