"""Visualisation: ground-truth overlays on images, and rerun logging of the rig in 3D."""

from __future__ import annotations

import zlib
from pathlib import Path

import cv2
import numpy as np

from picker.errors import PickerError
from picker.interfaces import Frame
from picker.rigs.sim import SimRig
from picker.sim.render import FrameTruth
from picker.visual_servo.align_result import AlignResult

#: Overlay colours (BGR); a class takes the one at crc32(name) mod 13. The classes come from
#: the scene, so the code names none; the default scene's four fall on 2, 8, 0 and 5.
_PALETTE = (
    (30, 170, 230),
    (220, 200, 60),
    (200, 120, 30),
    (60, 200, 230),
    (90, 90, 200),
    (160, 60, 160),
    (200, 60, 200),
    (40, 120, 200),
    (40, 160, 40),
    (120, 200, 90),
    (140, 90, 40),
    (80, 80, 80),
    (30, 90, 150),
)


def label_bgr(label: str) -> tuple[int, int, int]:
    """The overlay colour of a class: the same for a name in every run."""
    return _PALETTE[zlib.crc32(label.encode()) % len(_PALETTE)]


def draw_truth(image: np.ndarray, truth: FrameTruth) -> np.ndarray:
    """A copy of the image with each block's box, label and fiducial centres drawn on."""
    out = image.copy()
    for b in truth.in_view():
        color = label_bgr(b.label)
        assert b.box_px is not None  # in view
        x0, y0, x1, y1 = (int(round(v)) for v in b.box_px)
        cv2.rectangle(out, (x0, y0), (x1, y1), color, 1, cv2.LINE_AA)
        cv2.putText(
            out,
            f"{b.id}:{b.label}",
            (x0, max(y0 - 4, 10)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            color,
            1,
            cv2.LINE_AA,
        )
        for k, ((u, v), vis) in enumerate(zip(b.fiducials_px, b.fiducials_visible, strict=True)):
            if not vis:
                continue
            p = (int(round(u * 16)), int(round(v * 16)))
            cv2.drawMarker(out, (p[0] >> 4, p[1] >> 4), (255, 255, 0), cv2.MARKER_CROSS, 7, 1)
            cv2.putText(
                out, str(k), (int(u) + 3, int(v) - 3), cv2.FONT_HERSHEY_PLAIN, 0.7, (255, 255, 0), 1
            )
    return out


class RerunLog:
    """A rerun recording: ``spawn`` opens the viewer, ``save`` writes an .rrd file.

    Entity layout: ``world/arm/<frame>`` transforms, ``world/blocks`` boxes,
    ``world/camera`` pinhole with its ``image``.
    """

    def __init__(
        self, app: str = "picker", *, spawn: bool = False, save: str | Path | None = None
    ) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream(app)
        if save is not None:
            self.path = Path(save)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(self.path))
        if spawn:
            try:
                self.rec.spawn()
            except Exception as e:  # the viewer binary may be missing on a headless machine
                raise PickerError(
                    f"cannot spawn the rerun viewer ({e}); use --rerun-save FILE.rrd"
                ) from None

    def set_time(self, t: float, step: int | None = None) -> None:
        self.rec.set_time("sim_time", duration=t)
        if step is not None:
            self.rec.set_time("step", sequence=step)

    def log_pose(self, path: str, T: np.ndarray) -> None:
        self.rec.log(path, self.rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))

    def log_camera(
        self,
        T_world_camera: np.ndarray,
        K: np.ndarray,
        size: tuple[int, int],
        image_bgr: np.ndarray | None,
    ) -> None:
        rr = self.rr
        self.log_pose("world/camera", T_world_camera)
        self.rec.log(
            "world/camera",
            rr.Pinhole(
                image_from_camera=K, resolution=list(size), camera_xyz=rr.ViewCoordinates.RDF
            ),
        )
        if image_bgr is not None:
            self.rec.log("world/camera/image", rr.Image(image_bgr[..., ::-1]))

    def log_blocks(self, truth: FrameTruth, side: float) -> None:
        rr = self.rr
        from scipy.spatial.transform import Rotation

        centers, quats, labels = [], [], []
        for b in truth.blocks:
            T = b.T_world_block
            centers.append(T[:3, :3] @ [0, 0, -side / 2] + T[:3, 3])
            quats.append(Rotation.from_matrix(T[:3, :3]).as_quat())  # x y z w, as rerun wants
            labels.append(f"{b.id}:{b.label}")
        self.rec.log(
            "world/blocks",
            rr.Boxes3D(
                half_sizes=[[side / 2] * 3] * len(centers),
                centers=centers,
                quaternions=quats,
                labels=labels,
            ),
        )

    def log_image_points(self, path: str, points_px: np.ndarray, color=(255, 255, 0)) -> None:
        self.rec.log(path, self.rr.Points2D(points_px, colors=[color], radii=2.0))

    def log_scalar(self, path: str, value: float) -> None:
        self.rec.log(path, self.rr.Scalars(value))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def log_rig(rec: RerunLog, rig: SimRig, image: np.ndarray, truth: FrameTruth) -> None:
    """Log the simulated arm's frames, the blocks and the camera image."""
    rec.set_time(rig.clock.now())
    q = rig.arm.q_true
    for name, T in rig.true_model.joint_poses(q).items():
        rec.log_pose(f"world/arm/{name}", rig.world.T_world_base @ T)
    rec.log_pose("world/arm/tool", rig.arm.T_world_frame("tool"))
    rec.log_blocks(truth, rig.scene.block_side)
    cam = rig.camera.model
    rec.log_camera(truth.T_world_camera, cam.K, (cam.width, cam.height), image)


def log_sim_frame(rec: RerunLog, frame: Frame, rig: SimRig, every: int = 3) -> None:
    """Log every ``every``-th frame of a simulated run with the camera pose it was seen from."""
    rec.set_time(frame.t, frame.index)
    if frame.index % every == 0 and rig.camera.last_truth is not None:
        cam = rig.camera.model
        T = rig.camera.last_truth.T_world_camera
        rec.log_camera(T, cam.K, (cam.width, cam.height), frame.image)


def log_alignment(rec: RerunLog, result: AlignResult) -> None:
    """Log an alignment's error curve, measured features and s*."""
    for s in result.steps:
        rec.set_time(s.t)
        rec.log_scalar("align/error_rms_px", s.error_rms_px if np.isfinite(s.error_rms_px) else 0.0)
        if np.isfinite(s.features_px).all():
            rec.log_image_points("world/camera/image/features", s.features_px)
    rec.log_image_points("world/camera/image/s_star", result.s_star_px, color=(255, 0, 255))
