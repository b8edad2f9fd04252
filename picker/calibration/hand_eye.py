"""Eye-in-hand calibration: the camera's pose on the flange from board and flange poses.

For each view i the flange pose ``T_base_flange_i`` (robot forward kinematics, or a pose
file) and the board pose ``T_camera_board_i`` (``solvePnP`` on the detected corners) are
known; the board and the mount ``X = T_flange_camera`` are fixed, so for every pair (i, j)::

    A X = X B,   A = T_base_flange_i^-1 T_base_flange_j,   B = T_camera_board_i T_camera_board_j^-1

``cv2.calibrateHandEye`` solves it (Park, Horaud, Tsai, Andreff or Daniilidis). The residual
of a pair is ``E = (A X)^-1 (X B)``: its rotation angle [deg] and translation [mm]. The
board's pose in the base, ``T_base_flange_i X T_camera_board_i``, should be the same for
every view; its spread is the second measure reported.

Pose files: ViSP's ``rPe*.yaml`` (six numbers ``tx ty tz tux tuy tuz``: metres and a
theta-u rotation vector in radians, the same as OpenCV's Rodrigues vector).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from picker.calibration.boards import BoardDetection
from picker.camera import CameraModel
from picker.errors import ConfigError, PickerError
from picker.geometry import inv_T, make_T

__all__ = [
    "MAX_PAIR_MM",
    "MAX_PAIR_ROT_DEG",
    "METHODS",
    "HandEyeError",
    "HandEyeResult",
    "board_pose",
    "calibrate_hand_eye",
    "mean_pose",
    "load_pose_file",
    "pair_by_number",
    "pose_from_vector",
    "pose_to_vector",
]

METHODS = {
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


#: Refusal limits on the residual of any pose pair [deg, mm]. Measured worst pairs: good
#: rendered data 0.10 deg / 0.54 mm (chessboard), 0.21 deg / 1.1 mm (ChArUco); ViSP's real
#: Franka data 1.05 deg / 10.5 mm (park), 1.3 deg / 14.5 mm (andreff). One wrongly paired
#: view gives 33-66 deg / 100-290 mm, random poses 127 deg / 1.2 m. The limits are about
#: four times the real arm's worst and 25 times the simulator's.
MAX_PAIR_ROT_DEG = 5.0
MAX_PAIR_MM = 50.0


class HandEyeError(PickerError):
    """Hand-eye inputs that cannot make a calibration (too few, unpaired, degenerate,
    residuals no real rig gives)."""


def pose_from_vector(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """``[tx, ty, tz, tux, tuy, tuz]`` (m, theta-u rad) -> 4x4 pose."""
    a = np.asarray(v, float).ravel()
    R, _ = cv2.Rodrigues(a[3:6].reshape(3, 1))
    return make_T(R, a[:3])


def pose_to_vector(T: np.ndarray) -> np.ndarray:
    """4x4 pose -> ``[tx, ty, tz, tux, tuy, tuz]`` (m, theta-u rad)."""
    rv, _ = cv2.Rodrigues(np.asarray(T, float)[:3, :3])
    return np.concatenate([np.asarray(T, float)[:3, 3], rv.ravel()])


def load_pose_file(path: str | Path) -> np.ndarray:
    """Read a flange pose file (ViSP ``rPe*.yaml``: rows 6, cols 1, data of six numbers).

    Also accepted: a mapping with ``translation`` (3) and ``thetau`` (3), or a flat list of
    six numbers.

    Raises:
        ConfigError: unreadable, not YAML, or not six finite numbers.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(path, f"cannot read: {e}") from None
    text = re.sub(r"\A\s*%YAML:1\.0[^\n]*\n", "", text)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(path, f"not valid YAML: {str(e).splitlines()[0]}") from None
    values: object = data
    if isinstance(data, dict):
        if "data" in data:
            values = data["data"]
        elif "translation" in data and "thetau" in data:
            values = list(data["translation"]) + list(data["thetau"])
        else:
            raise ConfigError(path, "expected 'data' (6 numbers) or 'translation' and 'thetau'")
    flat = np.asarray(_flatten(values), dtype=object)
    try:
        v = flat.astype(float)
    except (TypeError, ValueError):
        raise ConfigError(path, f"pose values are not numbers: {values!r}", key="data") from None
    if v.size != 6:
        raise ConfigError(
            path, f"expected 6 numbers (tx ty tz tux tuy tuz), got {v.size}", key="data"
        )
    bad = [f"{n} = {x}" for n, x in zip(_POSE_NAMES, v, strict=True) if not math.isfinite(x)]
    if bad:
        raise ConfigError(path, f"pose values must be finite numbers: {', '.join(bad)}", key="data")
    reach = float(np.linalg.norm(v[:3]))
    if reach > MAX_FLANGE_REACH_M:
        raise ConfigError(
            path,
            f"the flange is {reach:g} m from the base: translations are in metres "
            f"(300 mm is 0.3; at most {MAX_FLANGE_REACH_M:g} m)",
            key="data",
        )
    angle = float(np.linalg.norm(v[3:]))
    if angle > 2 * math.pi:
        raise ConfigError(
            path,
            f"the rotation (tux tuy tuz) turns {angle:g} rad: theta-u is in radians, not "
            "degrees (90 deg is 1.5708)",
            key="data",
        )
    return pose_from_vector(v)


#: A flange pose file's translation beyond this [m] is in other units (mm): even large
#: industrial arms reach less.
MAX_FLANGE_REACH_M = 10.0


_POSE_NAMES = ("tx", "ty", "tz", "tux", "tuy", "tuz")


def _flatten(v: object) -> list:
    if isinstance(v, list | tuple):
        return [x for item in v for x in _flatten(item)]
    return [v]


def _numbered(files: Sequence[str], what: str) -> dict[int, str]:
    """The numbered files by their number; two with one number are an error naming both."""
    out: dict[int, str] = {}
    for f in files:
        n = _number(f)
        if n is not None and n in out:
            raise HandEyeError(f"two {what} are numbered {n}: {out[n]} and {f}")
        if n is not None:
            out[n] = f
    return out


def _number(name: str) -> int | None:
    m = re.findall(r"\d+", Path(name).stem)
    return int(m[-1]) if m else None


def pair_by_number(images: Sequence[str], poses: Sequence[str]) -> list[tuple[str, str]]:
    """Pair image and pose file names by the last number in each (``img3.png`` -> ``rPe3.yaml``).

    Raises:
        HandEyeError: fewer poses than images, names that do not pair (listed), or two
            images or two pose files of one number (which would share a pose).
    """
    if len(poses) < len(images):
        raise HandEyeError(
            f"fewer poses ({len(poses)}) than images ({len(images)}): every image needs the "
            "flange pose it was taken from"
        )
    by_num = _numbered(poses, "pose files")
    _numbered(images, "images")
    pairs, unpaired = [], []
    for im in images:
        n = _number(im)
        if n is None or n not in by_num:
            unpaired.append(im)
        else:
            pairs.append((im, by_num[n]))
    if unpaired:
        raise HandEyeError(
            f"images without a pose of the same number: {', '.join(unpaired)} "
            f"(poses: {', '.join(poses)})"
        )
    return pairs


def board_pose(det: BoardDetection, camera: CameraModel) -> tuple[np.ndarray, float]:
    """``T_camera_board`` from a detection (IPPE, refined by Levenberg-Marquardt) and its RMS
    reprojection error [px]."""
    obj = det.object_points.astype(np.float64)
    img = det.corners_px.astype(np.float64).reshape(-1, 1, 2)
    K, dist = camera.K, camera.dist
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise HandEyeError("solvePnP found no board pose")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
    R, _ = cv2.Rodrigues(rvec)
    return make_T(R, tvec.ravel()), rms


@dataclass
class HandEyeResult:
    """The mount and how well it explains the views.

    Attributes:
        T_flange_camera: the camera's pose on the flange (4x4, m).
        method: the solver.
        pair_rot_deg, pair_trans_mm: residual of each pose pair (i < j).
        board_rot_deg, board_trans_mm: each view's board-in-base pose against their mean.
        names: the views.
        pnp_rms_px: each view's board-pose reprojection RMS.
    """

    T_flange_camera: np.ndarray
    method: str
    pair_rot_deg: np.ndarray
    pair_trans_mm: np.ndarray
    board_rot_deg: np.ndarray
    board_trans_mm: np.ndarray
    names: list[str] = field(default_factory=list)
    pnp_rms_px: list[float] = field(default_factory=list)

    @property
    def translation_m(self) -> np.ndarray:
        return self.T_flange_camera[:3, 3].copy()

    @property
    def rotation_thetau_rad(self) -> np.ndarray:
        return pose_to_vector(self.T_flange_camera)[3:]

    def to_json(self) -> dict:
        """The ``--json`` object (translation_m, rotation_thetau_rad, residual_deg, residual_mm)."""
        return {
            "translation_m": [float(v) for v in self.translation_m],
            "rotation_thetau_rad": [float(v) for v in self.rotation_thetau_rad],
            "residual_deg": float(self.pair_rot_deg.mean()),
            "residual_mm": float(self.pair_trans_mm.mean()),
            "residual_max_deg": float(self.pair_rot_deg.max()),
            "residual_max_mm": float(self.pair_trans_mm.max()),
            "board_spread_deg": float(self.board_rot_deg.mean()),
            "board_spread_mm": float(self.board_trans_mm.mean()),
            "method": self.method,
            "views": len(self.names),
            "pairs": int(self.pair_rot_deg.size),
        }


def _angle_deg(R: np.ndarray) -> float:
    c = (np.trace(R) - 1.0) / 2.0
    return math.degrees(math.acos(float(np.clip(c, -1.0, 1.0))))


def mean_pose(Ts: Sequence[np.ndarray]) -> np.ndarray:
    """Chordal mean rotation (SVD projection of the summed matrices), mean translation."""
    U, _, Vt = np.linalg.svd(sum(T[:3, :3] for T in Ts))
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    return make_T(R, np.mean([T[:3, 3] for T in Ts], axis=0))


def calibrate_hand_eye(
    T_base_flange: Sequence[np.ndarray],
    T_camera_board: Sequence[np.ndarray],
    method: str = "park",
    names: Sequence[str] | None = None,
    *,
    max_pair_deg: float = MAX_PAIR_ROT_DEG,
    max_pair_mm: float = MAX_PAIR_MM,
) -> HandEyeResult:
    """Solve ``AX = XB`` for the camera mount ``X = T_flange_camera``.

    Args:
        T_base_flange: flange poses, one per view (4x4).
        T_camera_board: board poses in the camera, same order.
        method: park, horaud, tsai, andreff or daniilidis.
        names: labels of the views (for the report).
        max_pair_deg, max_pair_mm: refuse a mount with any pair's residual beyond these
            (see :data:`MAX_PAIR_ROT_DEG`, :data:`MAX_PAIR_MM` for why the defaults).

    Raises:
        HandEyeError: unknown method, unequal counts, fewer than 3 views, rotations too
            alike to determine the mount, or residuals beyond the limits (the worst pairs
            and views named).
    """
    if method not in METHODS:
        raise HandEyeError(f"unknown hand-eye method {method!r}; choose from {', '.join(METHODS)}")
    n = len(T_base_flange)
    if n != len(T_camera_board):
        raise HandEyeError(f"{n} flange poses but {len(T_camera_board)} board poses")
    if n < 3:
        raise HandEyeError(f"hand-eye calibration needs at least 3 views, got {n}")
    rel = [_angle_deg((inv_T(T_base_flange[0]) @ T)[:3, :3]) for T in T_base_flange[1:]]
    if max(rel) < 2.0:
        raise HandEyeError(
            f"the flange rotates at most {max(rel):.2f} deg between views: rotations about "
            "two different axes are needed to find the mount"
        )
    R, t = cv2.calibrateHandEye(
        [T[:3, :3] for T in T_base_flange],
        [T[:3, 3] for T in T_base_flange],
        [T[:3, :3] for T in T_camera_board],
        [T[:3, 3] for T in T_camera_board],
        method=METHODS[method],
    )
    X = make_T(R, t.ravel())
    rot, trans = _pair_residuals(T_base_flange, T_camera_board, X)
    boards = [Tf @ X @ Tc for Tf, Tc in zip(T_base_flange, T_camera_board, strict=True)]
    M = mean_pose(boards)
    b_rot = [_angle_deg((inv_T(M) @ B)[:3, :3]) for B in boards]
    b_trans = [1e3 * float(np.linalg.norm(B[:3, 3] - M[:3, 3])) for B in boards]
    result = HandEyeResult(
        T_flange_camera=X,
        method=method,
        pair_rot_deg=rot[np.triu_indices(n, 1)],
        pair_trans_mm=trans[np.triu_indices(n, 1)],
        board_rot_deg=np.array(b_rot),
        board_trans_mm=np.array(b_trans),
        names=list(names) if names is not None else [f"view{i}" for i in range(n)],
    )
    _check_residuals(result.names, rot, trans, max_pair_deg, max_pair_mm)
    return result


def _pair_residuals(
    T_base_flange: Sequence[np.ndarray], T_camera_board: Sequence[np.ndarray], X: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric n x n matrices of the pair residuals ``(AX)^-1 XB``: angle [deg], mm."""
    n = len(T_base_flange)
    rot, trans = np.zeros((n, n)), np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            A = inv_T(T_base_flange[i]) @ T_base_flange[j]
            B = T_camera_board[i] @ inv_T(T_camera_board[j])
            E = inv_T(A @ X) @ (X @ B)
            rot[i, j] = rot[j, i] = _angle_deg(E[:3, :3])
            trans[i, j] = trans[j, i] = 1e3 * float(np.linalg.norm(E[:3, 3]))
    return rot, trans


def _check_residuals(
    names: Sequence[str], rot: np.ndarray, trans: np.ndarray, max_deg: float, max_mm: float
) -> None:
    """Refuse residuals beyond ``max_deg`` / ``max_mm`` on any pair, naming the worst pairs
    and the views whose median pair is beyond them (the ones out of line with the rest)."""
    bad = (rot > max_deg) | (trans > max_mm) | ~np.isfinite(rot) | ~np.isfinite(trans)
    if not bad.any():
        return
    i_up, j_up = np.triu_indices(len(names), 1)
    score = np.maximum(rot / max_deg, trans / max_mm)[i_up, j_up]
    worst = [k for k in np.argsort(-score)[:3] if bad[i_up[k], j_up[k]]]
    pairs = ", ".join(
        f"{names[i_up[k]]}-{names[j_up[k]]} {rot[i_up[k], j_up[k]]:.1f} deg "
        f"{trans[i_up[k], j_up[k]]:.1f} mm"
        for k in worst
    )
    off_diag = ~np.eye(len(names), dtype=bool)
    median_deg = np.array([np.median(r[m]) for r, m in zip(rot, off_diag, strict=True)])
    median_mm = np.array([np.median(t[m]) for t, m in zip(trans, off_diag, strict=True)])
    out = [names[int(i)] for i in np.flatnonzero((median_deg > max_deg) | (median_mm > max_mm))]
    who = (
        f"views out of line with the rest: {', '.join(out)}"
        if out and len(out) < len(names)
        else "every view is out of line with the rest (poses of another session?)"
        if out
        else "no single view is out of line with the rest"
    )
    raise HandEyeError(
        f"hand-eye refused: pair residuals beyond what a real rig gives ({max_deg:g} deg / "
        f"{max_mm:g} mm over any pair), worst pairs {pairs}; {who}. Are the pose files "
        "paired with the right images, and did the board and camera stay put?"
    )


def compare_poses(T_est: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """``(translation difference [mm], rotation difference [deg])`` between two poses."""
    d = inv_T(T_ref) @ T_est
    return 1e3 * float(np.linalg.norm(T_est[:3, 3] - T_ref[:3, 3])), _angle_deg(d[:3, :3])
