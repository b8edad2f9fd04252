"""The simulated camera's renderer: the table seen through the *distorted* camera model.

How it works, and why:

1. Everything is drawn first into an *ideal* pinhole image (same focal length, no
   distortion, a canvas with a margin so that it covers every ray the real lens sees).
   In a pinhole image straight 3D edges stay straight, so each face is an exact polygon
   (drawn anti-aliased with sub-pixel vertices) or an exact homography of its texture.
2. The ideal image is resampled into the 640x480 sensor image through a remap table built
   once from ``CameraModel.normalize``: each sensor pixel looks up the undistorted ray it
   sees. This is the OpenCV distortion model applied exactly, per pixel.
3. Lighting (gain, colour cast, linear gradient), defocus blur and sensor noise last.

Occlusion is the painter's algorithm over blocks sorted far to near; the blocks never
interpenetrate (placement keeps them apart), so this is exact for this world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from picker.camera import CameraModel
from picker.geometry import inv_T, transform_points
from picker.sim.raster import NEAR, fill_aa, fill_exact, sensor_rays
from picker.sim.scene import LightingSpec, sample_uniform
from picker.sim.textures import TOP_TEXTURE_PX, block_top, table_texture
from picker.sim.world import Block, World

_BACKGROUND = (55.0, 52.0, 50.0)  # floor beyond the table, BGR
_TABLE_PX_PER_M = 1500.0
_LIGHT_DIR = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])  # towards the lamp


@dataclass(frozen=True)
class Lighting:
    """One frame's lighting and sensor effects."""

    gain_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gradient: float = 0.0  # relative brightness change from image centre to edge
    gradient_angle: float = 0.0  # rad, direction of increasing brightness in the image
    noise_sigma: float = 0.0  # grey levels
    blur_sigma: float = 0.0  # px
    seed: int = 0  # for the sensor noise

    @staticmethod
    def sample(spec: LightingSpec, rng: np.random.Generator) -> Lighting:
        k = sample_uniform(rng, spec.intensity)
        gains = k * (1.0 + spec.color_jitter * rng.uniform(-1, 1, 3))
        return Lighting(
            gain_bgr=(float(gains[0]), float(gains[1]), float(gains[2])),
            gradient=sample_uniform(rng, spec.gradient),
            gradient_angle=float(rng.uniform(0, 2 * math.pi)),
            noise_sigma=sample_uniform(rng, spec.noise_sigma),
            blur_sigma=sample_uniform(rng, spec.blur_sigma),
            seed=int(rng.integers(1 << 31)),
        )


@dataclass
class BlockTruth:
    """Ground truth of one block in one frame.

    Attributes:
        fiducials_px: 4 x 2 projected fiducial centres (distorted pixels), in the order of
            ``Block.fiducials_block``.
        fiducials_visible: (4,) bool: in the image and not hidden by a nearer block.
        box_px: (x0, y0, x1, y1) of the block's visible outline clipped to the image, or None
            when the block is not in view.
    """

    id: int
    label: str
    T_world_block: np.ndarray
    T_camera_block: np.ndarray
    fiducials_px: np.ndarray
    fiducials_visible: np.ndarray
    box_px: tuple[float, float, float, float] | None
    held: bool


@dataclass
class FrameTruth:
    T_world_camera: np.ndarray
    blocks: list[BlockTruth] = field(default_factory=list)

    def in_view(self) -> list[BlockTruth]:
        return [b for b in self.blocks if b.box_px is not None]

    def to_json(self) -> dict:
        """The truth as JSON-ready data (``picker sim render --truth``)."""
        return {
            "T_world_camera": self.T_world_camera.round(6).tolist(),
            "blocks": [
                {
                    "id": b.id,
                    "label": b.label,
                    "held": b.held,
                    "T_world_block": b.T_world_block.round(6).tolist(),
                    "box_px": None if b.box_px is None else [round(v, 3) for v in b.box_px],
                    "fiducials_px": [
                        [round(float(u), 4), round(float(v), 4)] for u, v in b.fiducials_px
                    ],
                    "fiducials_visible": [bool(v) for v in b.fiducials_visible],
                }
                for b in self.blocks
            ],
        }


_NOISE_MARGIN = 64


class Renderer:
    """Renders a :class:`World` from a camera pose through a distorted camera model.

    Example:
        >>> from picker.poses import camera_down
        >>> from picker.sim.world import make_world
        >>> world = make_world(load_scene(data_path("sim", "default.toml")), seed=1)
        >>> image, truth = Renderer(sim_camera()).render(world, camera_down(0.2, 0.0, 0.25))
        >>> image.shape, len(truth.in_view()) > 0
        ((480, 640, 3), True)
    """

    def __init__(self, camera: CameraModel) -> None:
        self.camera = camera
        w, h = camera.width, camera.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        xy = sensor_rays(camera, np.column_stack([u.ravel(), v.ravel()]))
        ideal = xy * [camera.fx, camera.fy] + [camera.cx, camera.cy]
        ideal[:, 0] += camera.skew * xy[:, 1]
        lo = np.floor(ideal.min(axis=0)) - 4
        hi = np.ceil(ideal.max(axis=0)) + 4
        self.offset = -lo  # ideal-canvas pixel = ideal pixel + offset
        self.canvas_size = (int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1)  # (w, h)
        self.K_ideal = camera.K.copy()
        self.K_ideal[0, 2] += self.offset[0]
        self.K_ideal[1, 2] += self.offset[1]
        mx = (ideal[:, 0] + self.offset[0]).reshape(h, w).astype(np.float32)
        my = (ideal[:, 1] + self.offset[1]).reshape(h, w).astype(np.float32)
        self._map1, self._map2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
        gu = (u - w / 2) / (w / 2)
        gv = (v - h / 2) / (h / 2)
        self._grid = (gu.astype(np.float32), gv.astype(np.float32))
        self._ones = np.ones((h, w), np.float32)
        self._noise_bank: np.ndarray | None = None
        self._table_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._canvas = np.empty((self.canvas_size[1], self.canvas_size[0], 3), np.uint8)

    # -- geometry -----------------------------------------------------------------------

    @property
    def sensor_to_canvas(self) -> tuple[np.ndarray, np.ndarray]:
        """The lens map: for each sensor pixel (H x W), where on the ideal canvas it looks
        (x, y float32 maps), exactly as the renderer warps: its fixed-point map (1/32 px)."""
        mx, my = cv2.convertMaps(self._map1, self._map2, cv2.CV_32FC1)
        return mx, my

    def ideal_px(self, P_c: np.ndarray) -> np.ndarray:
        """Camera-frame points (N x 3) to ideal-canvas pixels (N x 2), where props draw."""
        p = P_c @ self.K_ideal.T
        return p[:, :2] / p[:, 2:3]

    # -- drawing ------------------------------------------------------------------------

    def _table(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        key = id(world.scene)
        if key not in self._table_cache:
            s = world.scene
            tex = table_texture(s.table_size, s.table_color, s.bins, _TABLE_PX_PER_M, seed=0)
            k = 1.0 / _TABLE_PX_PER_M
            # texel (col, row, 1) -> world (x, y, 1); texel centres at integers
            A = np.array(
                [
                    [0.0, -k, s.table_size[0] / 2 - 0.5 * k],
                    [-k, 0.0, s.table_size[1] / 2 - 0.5 * k],
                    [0.0, 0.0, 1.0],
                ]
            )
            self._table_cache[key] = (tex, A)
        return self._table_cache[key]

    def _draw_table(self, canvas: np.ndarray, world: World, T_camera_world: np.ndarray) -> None:
        tex, A = self._table(world)
        # plane z = 0: (x, y, 1) -> camera point = [r1 r2 t] (x, y, 1)
        M = T_camera_world[:3, [0, 1, 3]]
        H = self.K_ideal @ M @ A
        cv2.warpPerspective(
            tex,
            H,
            self.canvas_size,
            dst=canvas,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=_BACKGROUND,
        )

    def _draw_block(self, canvas: np.ndarray, block: Block, T_camera_block: np.ndarray) -> None:
        corners_c = transform_points(T_camera_block, block.corners_block())
        if np.any(corners_c[:, 2] < NEAR):
            return
        px = self.ideal_px(corners_c)
        cam_b = inv_T(T_camera_block)[:3, 3]  # camera centre in the block frame
        wood_bgr = np.array([120.0, 170.0, 205.0])
        h = block.side / 2
        R_wb = block.T_world_block[:3, :3]
        # side faces: (outward normal in block frame, corner indices top0 top1 bottom1 bottom0)
        faces = (
            ((1, 0), (0, 3, 7, 4)),
            ((0, 1), (1, 0, 4, 5)),
            ((-1, 0), (2, 1, 5, 6)),
            ((0, -1), (3, 2, 6, 7)),
        )
        for (nx, ny), idx in faces:
            n_b = np.array([nx, ny, 0.0])
            face_center = np.array([nx * h, ny * h, -h])
            if n_b @ (cam_b - face_center) <= 0:
                continue  # facing away
            shade = 0.45 + 0.4 * max(0.0, float((R_wb @ n_b) @ _LIGHT_DIR))
            color = tuple(float(c) for c in wood_bgr * shade)
            fill_aa(canvas, px[list(idx)], color)
        if cam_b[2] <= 0:
            return  # camera below the top face: the top is not visible
        top = px[:4]
        top_shade = 0.55 + 0.45 * float((R_wb @ [0, 0, 1.0]) @ _LIGHT_DIR)
        color = tuple(float(c) for c in wood_bgr * top_shade)
        fill_aa(canvas, top, color)
        self._warp_top(canvas, block, top, top_shade)
        squares = transform_points(T_camera_block, block.fiducial_squares_block().reshape(-1, 3))
        fpx = self.ideal_px(squares).reshape(4, 4, 2)
        red = np.array(block.fiducial_color_bgr, np.float32) * (0.6 + 0.4 * top_shade)
        for quad in fpx:
            fill_exact(canvas, quad, red)

    def _warp_top(self, canvas: np.ndarray, block: Block, top_px: np.ndarray, shade: float) -> None:
        tex = block_top(
            block.label, block.texture_seed, block.paint_bgr, block.glyph_fraction, block.face
        )
        n = TOP_TEXTURE_PX - 1
        # Texel-centre corners matching corners_block()[:4] = (+x,+y) (-x,+y) (-x,-y) (+x,-y):
        # texel columns run along the block's -y, rows along -x (seen from above, x up).
        src = np.array([[0, 0], [0, n], [n, n], [n, 0]], np.float32)
        x0, y0 = np.floor(top_px.min(axis=0)).astype(int)
        x1, y1 = np.ceil(top_px.max(axis=0)).astype(int) + 1
        cw, ch = self.canvas_size
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cw), min(y1, ch)
        if x1 <= x0 or y1 <= y0:
            return
        # Shrink the face by a quarter pixel so the hard-edged warp stays inside the
        # anti-aliased polygon drawn beneath it.
        c = top_px.mean(axis=0)
        dst = c + (top_px - c) * (1 - 0.5 / max(np.ptp(top_px, axis=0).max(), 1.0))
        H = cv2.getPerspectiveTransform(src, np.asarray(dst - [x0, y0], np.float32))
        roi = canvas[y0:y1, x0:x1]
        shaded = cv2.convertScaleAbs(tex, alpha=shade)
        cv2.warpPerspective(
            shaded,
            H,
            (x1 - x0, y1 - y0),
            dst=roi,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )

    # -- public -------------------------------------------------------------------------

    def render_ideal(self, world: World, T_world_camera: np.ndarray) -> np.ndarray:
        """The undistorted, noise-free canvas (for inspection and tests)."""
        T_camera_world = inv_T(T_world_camera)
        canvas = self._canvas
        self._draw_table(canvas, world, T_camera_world)
        for prop in world.props:
            prop.draw_ideal(self, canvas, T_camera_world)
        order = sorted(
            world.blocks,
            key=lambda b: (
                -float(np.linalg.norm(transform_points(T_camera_world, b.T_world_block[:3, 3])[0]))
            ),
        )
        for b in order:
            self._draw_block(canvas, b, T_camera_world @ b.T_world_block)
        return canvas

    def render(
        self, world: World, T_world_camera: np.ndarray, lighting: Lighting | None = None
    ) -> tuple[np.ndarray, FrameTruth]:
        """Render one BGR uint8 frame (H x W x 3) and its ground truth."""
        lighting = lighting or Lighting()
        canvas = self.render_ideal(world, T_world_camera)
        img = cv2.remap(canvas, self._map1, self._map2, cv2.INTER_LINEAR)
        img = self._apply_lighting(img, lighting)
        return img, self.truth(world, T_world_camera)

    def _apply_lighting(self, img: np.ndarray, L: Lighting) -> np.ndarray:
        if L.blur_sigma > 0.05:
            img = cv2.GaussianBlur(img, (0, 0), L.blur_sigma)
        gu, gv = self._grid
        c, s = L.gradient * math.cos(L.gradient_angle), L.gradient * math.sin(L.gradient_angle)
        g = cv2.scaleAdd(gu, c, cv2.scaleAdd(gv, s, self._ones))
        gain = cv2.merge([g * np.float32(k) for k in L.gain_bgr])
        f = cv2.multiply(img, gain, dtype=cv2.CV_32F)
        if L.noise_sigma > 0:
            f = cv2.scaleAdd(self._noise_window(L.seed), float(L.noise_sigma), f)
        return cv2.convertScaleAbs(cv2.max(f, 0.0))

    def _noise_window(self, seed: int) -> np.ndarray:
        """Unit Gaussian sensor noise, H x W x 3.

        Drawing 0.9 M normals per frame costs more than the rest of the frame, so noise is
        cut from a bank drawn once (three fields, each with a margin) at a random offset;
        over 10^4 distinct windows keep consecutive frames' noise unrelated in practice.
        """
        if self._noise_bank is None:
            rng = np.random.default_rng(12345)
            h, w = self.camera.height, self.camera.width
            m = _NOISE_MARGIN
            self._noise_bank = rng.standard_normal((3, h + m, w + m, 3), dtype=np.float32)
        rng = np.random.default_rng(seed)
        k = int(rng.integers(3))
        dy, dx = (int(v) for v in rng.integers(_NOISE_MARGIN, size=2))
        return self._noise_bank[k, dy : dy + self.camera.height, dx : dx + self.camera.width]

    def truth(self, world: World, T_world_camera: np.ndarray) -> FrameTruth:
        """Ground truth of every block for a camera pose (projected through distortion)."""
        cam = self.camera
        T_camera_world = inv_T(T_world_camera)
        out = FrameTruth(T_world_camera=np.asarray(T_world_camera, float).copy())
        hulls: list[tuple[float, np.ndarray]] = []
        records = []
        for b in world.blocks:
            T_cb = T_camera_world @ b.T_world_block
            corners_c = transform_points(T_cb, b.corners_block())
            fid_c = transform_points(T_cb, b.fiducials_block)
            fid_px = cam.project(fid_c)
            box = None
            if np.all(corners_c[:, 2] > NEAR):
                cpx = cam.project(corners_c)
                hull = cv2.convexHull(cpx.astype(np.float32))
                hulls.append((float(np.linalg.norm(T_cb[:3, 3])), hull))
                x0, y0 = np.clip(cpx.min(axis=0), 0, [cam.width - 1, cam.height - 1])
                x1, y1 = np.clip(cpx.max(axis=0), 0, [cam.width - 1, cam.height - 1])
                if x1 - x0 >= 2 and y1 - y0 >= 2 and np.isfinite(cpx).all():
                    box = (float(x0), float(y0), float(x1), float(y1))
            records.append((b, T_cb, fid_px, fid_c, box))
        for b, T_cb, fid_px, fid_c, box in records:
            vis = cam.in_image(fid_px) & (fid_c[:, 2] > NEAR)
            if (inv_T(T_cb)[:3, 3][2]) <= 0:
                vis[:] = False  # seen from below the top face
            d = float(np.linalg.norm(T_cb[:3, 3]))
            for i in np.flatnonzero(vis):
                pt = (float(fid_px[i, 0]), float(fid_px[i, 1]))
                for dist, hull in hulls:
                    if dist < d - 1e-9 and cv2.pointPolygonTest(hull, pt, False) >= 0:
                        vis[i] = False
                        break
            out.blocks.append(
                BlockTruth(
                    id=b.id,
                    label=b.label,
                    T_world_block=b.T_world_block.copy(),
                    T_camera_block=T_cb,
                    fiducials_px=fid_px,
                    fiducials_visible=vis,
                    box_px=box,
                    held=b.held,
                )
            )
        return out
