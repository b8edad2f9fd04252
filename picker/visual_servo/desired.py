"""Desired features s*: where the block's fiducials should be when the camera is aligned.

The desired camera pose is above the block's top face at a set height, optical axis down,
its image axes along the block's edges (of the four equivalent turns of the symmetric square,
the one nearest the current camera yaw). An arm that cannot reach that pose exactly (the
4-joint arm has no wrist roll, so its camera's yaw follows the waist) gets the nearest pose
it can reach, from IK with the rotation about the optical axis left free; s* is the square
projected from there through the controller's camera model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from picker.camera import CameraModel
from picker.errors import PickerError, UnreachableError
from picker.geometry import inv_T, make_T, rot_z, transform_points
from picker.kinematics import ArmModel
from picker.poses import R_DOWN, reach_camera_pose
from picker.visual_servo.depth import square_object_points


@dataclass(frozen=True)
class DesiredFeatures:
    """s* for one block.

    Attributes:
        pixels_px: 4 x 2 desired fiducial pixels, in the tracker's corner identities.
        xy: 4 x 2 the same in normalized coordinates.
        Z: (4,) depths of the fiducials at the desired pose [m].
        q: joint angles of the desired (reachable) pose.
        T_base_camera: the desired camera pose.
        yaw_free: the pose came from IK with the rotation about the optical axis left free
            (the arm cannot turn the image on its own), so s*'s in-plane rotation is only the
            model's prediction; see :func:`with_rotation_of`.
    """

    pixels_px: np.ndarray
    xy: np.ndarray
    Z: np.ndarray
    q: np.ndarray
    T_base_camera: np.ndarray
    yaw_free: bool = False  # the arm could not take the full pose: image rotation not chosen


def desired_camera_pose(
    T_base_square: np.ndarray, height: float, T_base_camera_now: np.ndarray
) -> np.ndarray:
    """Camera ``height`` m above the square's centre, looking down, axes along its edges."""
    R_sq = T_base_square[:3, :3]
    yaw_sq = math.atan2(R_sq[1, 0], R_sq[0, 0])
    R_now = T_base_camera_now[:3, :3]
    # For R = rot_z(yaw) @ R_DOWN the optical x axis is (sin yaw, -cos yaw, 0).
    yaw_now = math.atan2(R_now[0, 0], -R_now[1, 0])
    turns = np.round((yaw_now - yaw_sq) / (math.pi / 2))
    yaw = yaw_sq + turns * math.pi / 2
    R = rot_z(yaw) @ R_DOWN
    centre = T_base_square[:3, 3] + [0.0, 0.0, height]
    return make_T(R, centre)


def desired_features(
    arm: ArmModel,
    camera: CameraModel,
    q_now: np.ndarray,
    T_camera_square: np.ndarray,
    square_side: float,
    height: float,
    min_height: float | None = None,
    yaw_free_height: float | None = None,
    try_full: bool = True,
    limit_margin: float = 0.05,
) -> DesiredFeatures:
    """s* from the square's estimated pose in the current camera frame.

    Args:
        arm: the controller's kinematic model (with its belief of the camera mount).
        camera: the controller's camera model.
        q_now: current joint angles.
        T_camera_square: estimated pose of the fiducial square (e.g. from IPPE_SQUARE),
            corners in the tracker's identity order.
        square_side: distance between adjacent fiducial centres [m].
        height: camera height above the top face at the desired pose [m].
        min_height: if the arm cannot reach ``height``, try lower in 1 cm steps down to this.
        yaw_free_height: the height to start from when only the pose with a free rotation
            about the optical axis is reachable (an arm without wrist roll). Such an arm moves
            the camera sideways with the waist alone, one encoder tick at a time: at 0.2 m
            over a block 0.2 m from the base one tick shifts the image 1.05 px, so s* may
            lie half a tick (0.5 px) from every pose the arm can take; from higher up a
            tick is a smaller image step (0.88 px at 0.24 m).
        limit_margin: a plan must keep every joint this far inside its limits [rad].
        try_full: try the full pose first (skip for arms that cannot take it: the failing
            IK over every height costs ~0.15 s).
    """
    min_height = height if min_height is None else min_height
    T_base_camera_now = arm.fk(q_now, "camera")
    T_base_square = T_base_camera_now @ T_camera_square
    # The square's normal may tilt a little in the estimate; a block lies flat on the table.
    R = T_base_square[:3, :3]
    yaw = math.atan2(R[1, 0], R[0, 0])
    if R[2, 2] < 0.5:
        raise PickerError(
            f"the fiducial square's estimated normal points {np.round(R[:, 2], 2).tolist()} in "
            "the base frame, not up: its corners are not in counter-clockwise order"
        )
    flat = make_T(rot_z(yaw), T_base_square[:3, 3])
    found = _highest_reachable(
        arm, flat, T_base_camera_now, q_now, height, min_height,
        height if yaw_free_height is None else yaw_free_height, try_full, limit_margin,
    )  # fmt: skip
    if found is None:
        raise UnreachableError(
            f"no pose {min_height:.2f}-{height:.2f} m above the block is reachable",
            residual=float("nan"),
            q=q_now,
        )
    q_star, full = found
    T_base_cam_star = arm.fk(q_star, "camera")
    T_cstar_square = inv_T(T_base_cam_star) @ flat
    P = transform_points(T_cstar_square, square_object_points(square_side))
    return DesiredFeatures(
        pixels_px=camera.project(P),
        xy=P[:, :2] / P[:, 2:3],
        Z=P[:, 2].copy(),
        q=q_star,
        T_base_camera=T_base_cam_star,
        yaw_free=not full,
    )


def _highest_reachable(
    arm: ArmModel,
    flat: np.ndarray,
    T_base_camera_now: np.ndarray,
    q_now: np.ndarray,
    height: float,
    min_height: float,
    yaw_free_height: float,
    try_full: bool,
    limit_margin: float,
) -> tuple[np.ndarray, bool] | None:
    """(q*, whether it is the full pose) above the block lying at ``flat``, or None.

    The full pose at the highest height the arm reaches it; else (no wrist roll, or the
    wrist on its limit over a block near the base) the pose with the rotation about the
    optical axis left free, again as high as possible. Heights go down in 1 cm steps.
    """
    for full in (True, False) if try_full else (False,):
        top = height if full else yaw_free_height
        for h in np.arange(top, min(min_height, top) - 1e-9, -0.01):
            T_target = desired_camera_pose(flat, float(h), T_base_camera_now)
            try:
                q = reach_camera_pose(arm, T_target, q0=q_now, best_effort=not full, full=full)
            except UnreachableError:
                continue
            # The real arm's solution differs from the model's by its calibration errors; a
            # plan that leaves no room at a joint limit can be unreachable in reality.
            if np.all(q >= arm.lower + limit_margin) and np.all(q <= arm.upper - limit_margin):
                return q, full
    return None


def with_rotation_of(
    desired: DesiredFeatures, camera: CameraModel, seen_px: np.ndarray
) -> DesiredFeatures:
    """s* turned in the image plane to the rotation of the square as seen now.

    For an arm that cannot turn the image without moving it (no wrist roll: the camera's
    yaw follows the waist), the image rotation at the aligned pose is whatever the arm's
    position gives, and the model predicts it only as well as it knows the camera (a 3 %
    principal-point error puts the block ~3 mm off, and the waist, with the yaw, 1 deg off).
    Close to s* the image shows that rotation directly; this keeps s*'s centre and size and
    takes its rotation from the image, so s* is a shape the arm can actually produce.

    Args:
        seen_px: 4 x 2 current features, corresponding to ``desired.pixels_px``.
    """
    p = desired.pixels_px
    c_s, c_m = p.mean(axis=0), seen_px.mean(axis=0)
    a, b = p - c_s, seen_px - c_m
    theta = math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a * b)))
    c, s = math.cos(theta), math.sin(theta)
    px = c_s + a @ np.array([[c, s], [-s, c]])
    xy = camera.normalize(px)
    return DesiredFeatures(px, xy, desired.Z, desired.q, desired.T_base_camera, desired.yaw_free)


def with_shape_the_arm_can_show(
    desired: DesiredFeatures, camera: CameraModel, J: np.ndarray, frames_px: np.ndarray
) -> DesiredFeatures:
    """s* plus the part of the error ``s - s*`` that no joint motion can change.

    s* is drawn through the controller's models. Where they are off (a focal length 3 %
    out, a camera mount turned 2 deg), s* is a shape that no camera pose shows, and the
    error keeps a residual whatever the arm does. Near s* the image moves by ``J dq`` for a
    joint step ``dq``, so the error splits into ``P e``, in the range of the feature
    Jacobian ``J`` (what the arm can cancel), and ``u = (I - P) e`` (what it cannot), with
    ``P = U U^T`` from the thin SVD ``J = U S V^T``. Over ``n`` frames ``u`` is the mean
    ``u_bar`` of each frame's ``(I - P) e_k`` (the arm's steps between them lie in the range
    of ``J`` and drop out), and the image's noise is in it, ``tr(var u_k) / n`` of its
    squared norm. So ``u_bar`` is shrunk by the fraction of it that is not noise::

        s*' = s* + w u_bar,   w = max(0, 1 - tr(var u_k) / (n ||u_bar||^2))

    ``s - s*'`` is then all reachable where the models are off (w near 1), and ``s*'`` is
    ``s*`` where they are not (w near 0: noise alone is not taken as a shape). Its centre,
    depth and (with a wrist roll) rotation stay the models'. Fewer than 2 frames: ``s*``.

    Args:
        J: m x n feature Jacobian (``L eJe``) at the arm's pose, normalized units per rad,
            rows in :func:`~picker.visual_servo.features.stack` order.
        frames_px: k x 4 x 2 features seen (distorted pixels), corresponding to
            ``desired.pixels_px``: every frame at rest since the fine phase began.

    Example:
        >>> cam = CameraModel(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
        ...                   np.zeros(5), 640, 480)
        >>> d = DesiredFeatures(cam.project(np.c_[np.full((4, 2), 0.0), np.ones(4)]),
        ...                     np.zeros((4, 2)), np.ones(4), np.zeros(1), np.eye(4))
        >>> J = np.tile([1.0, 0.0], 4)[:, None]  # one joint: all points move along x
        >>> seen = cam.project(np.c_[[[0.01, 0.0], [0.0, 0.002], [0, 0], [0, 0]], np.ones(4)])
        >>> np.round(with_shape_the_arm_can_show(d, cam, J, [seen, seen]).pixels_px - 320,
        ...          2)[:, 0]  # noiseless: the x shape and point 1's y, not the mean x
        array([ 3.75, -1.25, -1.25, -1.25])
    """
    frames = np.asarray(frames_px, float).reshape(-1, 4, 2)
    n = len(frames)
    if n < 2:
        return desired
    U, sv, _ = np.linalg.svd(np.asarray(J, float), full_matrices=False)
    rank = int(np.sum(sv > 1e-12 * sv.max())) if sv.size else 0
    U = U[:, :rank]
    e = (camera.normalize(frames.reshape(-1, 2)).reshape(n, 4, 2) - desired.xy).reshape(n, -1)
    u = e - (e @ U) @ U.T
    u_bar = u.mean(axis=0)
    energy = float(u_bar @ u_bar)
    noise = float(np.sum(np.var(u, axis=0, ddof=1))) / n
    w = max(0.0, 1.0 - noise / energy) if energy > 0 else 0.0
    xy = desired.xy + w * u_bar.reshape(-1, 2)
    px = camera.project(np.c_[xy, np.ones(len(xy))])
    return DesiredFeatures(px, xy, desired.Z, desired.q, desired.T_base_camera, desired.yaw_free)
