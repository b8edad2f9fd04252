"""Synthetic, labelled detector images from the simulated world, with domain randomisation.

One image per (seed, index): a world drawn from the scene with the ``[detector]`` ranges
(0..n blocks at any yaw, distractor props, a random table top and floor), a camera pose
near the survey pose or close above a block (blocks cut by the image border), the frame
rendered through the distorted camera at 640x480 with random lighting, then an occluder,
motion blur, saturation or greyscale, a resize to the stored size and JPEG compression.

A label box is the block's outline (all 8 cube corners) clipped to the image, in stored-
image pixels. Blocks with less than ``min_visible`` of their outline in view (cut by
the border, or under an occluder), or less than ``min_glyph_visible`` of the square
their class glyph is painted in (for a class given as a photo, ``[blocks.faces]``, the same
middle square of the photo; the only thing that tells the classes apart), are marked
``ignore`` (COCO ``iscrowd``, Pascal VOC's "difficult"): neither a miss nor a false
positive in evaluation, left out of training.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from picker.camera import CameraModel, load_camera
from picker.detection.config import Randomisation
from picker.geometry import make_T, rot_x, rot_y, transform_points
from picker.paths import sim_camera_path
from picker.poses import SURVEY_EYE, camera_down
from picker.sim.distractors import Surface, random_props
from picker.sim.render import Lighting, Renderer
from picker.sim.scene import LightingSpec, Scene
from picker.sim.world import PlacementError, World, make_world

#: Boxes smaller than this (px, stored image) are ignored.
MIN_BOX_PX = 6.0


def label_ignored(
    box: tuple[float, float, float, float], visible: float, glyph_visible: float, r: Randomisation
) -> bool:
    """The label rule (module docstring): a block is ``ignore`` (COCO iscrowd) with less
    than ``r.min_visible`` of its outline or ``r.min_glyph_visible`` of its glyph's square
    in view, or a box side under :data:`MIN_BOX_PX`. Shared by the synthetic labels and
    the arm's own (:mod:`picker.detection.self_label`)."""
    small = min(box[2] - box[0], box[3] - box[1]) < MIN_BOX_PX
    return bool(visible < r.min_visible or glyph_visible < r.min_glyph_visible or small)


@dataclass
class Sample:
    """One labelled image.

    Attributes:
        image: BGR uint8, H x W x 3 at the stored size (already JPEG-decoded).
        jpeg: the encoded image (what a dataset writes).
        boxes: N x 4 float (x0, y0, x1, y1) in image pixels.
        labels: N class names.
        ignore: (N,) bool, too little of the block (or of its glyph) in view to count.
        visible: (N,) share of the block's outline in view and unoccluded.
        glyph_visible: (N,) the same for the square its glyph is painted in.
    """

    image: np.ndarray
    jpeg: bytes
    boxes: np.ndarray
    labels: list[str]
    ignore: np.ndarray
    visible: np.ndarray
    glyph_visible: np.ndarray


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A random surface pattern, BGR uint8 h x w: plain, grain, tiles, cloth or stripes."""
    base = rng.uniform(25, 235, 3)
    kind = int(rng.integers(5))
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    if kind == 0:
        v = np.zeros((h, w), np.float32)
    elif kind == 1:  # wood grain
        a = rng.uniform(0, math.pi)
        u = x * math.cos(a) + y * math.sin(a)
        v = np.sin(u * rng.uniform(0.05, 0.3) + 2 * np.sin(y * 0.02)).astype(np.float32)
    elif kind == 2:  # tiles or a checkerboard
        p = int(rng.integers(8, 60))
        v = (((x // p) + (y // p)) % 2).astype(np.float32) * 2 - 1
    elif kind == 3:  # cloth: blurred noise
        v = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 3)  # type: ignore[assignment]  # cv2 stubs widen the dtype
        v /= max(float(np.abs(v).max()), 1e-6)
    else:  # stripes
        p = rng.uniform(6, 40)  # type: ignore[assignment]  # a float period
        v = np.sign(np.sin(x * (2 * math.pi / p))).astype(np.float32)
    amp = rng.uniform(0.03, 0.35)
    second = rng.uniform(25, 235, 3)
    t = (0.5 + 0.5 * v)[..., None] * amp
    img = base * (1 - t) + second * t
    img *= 1.0 + 0.03 * rng.standard_normal((h, w, 1)).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def random_surface(rng: np.random.Generator, scene: Scene, px_per_m: float = 400.0) -> Surface:
    """A random floor with a random table top on it (size from the scene), as one plane."""
    ext = (0.6, 0.6)
    n = int(2 * ext[0] * px_per_m)
    tex = _texture(rng, n, n)
    th, tw = (int(s * px_per_m) for s in scene.table_size)
    r0, c0 = (n - th) // 2, (n - tw) // 2
    tex[r0 : r0 + th, c0 : c0 + tw] = _texture(rng, th, tw)
    for b in scene.bins:
        if rng.random() < 0.5:
            continue
        rr = int((ext[0] - b.center[0]) * px_per_m)
        cc = int((ext[1] - b.center[1]) * px_per_m)
        hr, hc = int(b.size[0] * px_per_m / 2), int(b.size[1] * px_per_m / 2)
        color = [float(v) for v in rng.uniform(20, 240, 3)]
        cv2.rectangle(tex, (cc - hc, rr - hr), (cc + hc, rr + hr), color, -1)
    return Surface(tex, ext)


def _tilt(T: np.ndarray, rng: np.random.Generator, max_deg: float) -> np.ndarray:
    a, b = np.radians(rng.uniform(-max_deg, max_deg, 2))
    return make_T(T[:3, :3] @ rot_x(float(a)) @ rot_y(float(b)), T[:3, 3])


def _occluder(rng: np.random.Generator, w: int, h: int) -> tuple[np.ndarray, tuple]:
    """A mask (h x w uint8) of a gripper finger or a hand entering from an image edge."""
    mask = np.zeros((h, w), np.uint8)
    edge = int(rng.integers(4))
    along = rng.uniform(0.1, 0.9)
    depth = rng.uniform(0.15, 0.45)
    if rng.random() < 0.5:  # finger: a long rectangle from the edge
        half = rng.uniform(0.04, 0.1) * w
        if edge in (0, 1):  # top or bottom
            x = along * w
            y0, y1 = (0, depth * h) if edge == 0 else (h - depth * h, h)
            pts = [(x - half, y0), (x + half, y0), (x + half, y1), (x - half, y1)]
        else:
            y = along * h
            x0, x1 = (0, depth * w) if edge == 2 else (w - depth * w, w)
            pts = [(x0, y - half), (x1, y - half), (x1, y + half), (x0, y + half)]
        cv2.fillPoly(mask, [np.asarray(pts, np.int32)], 255)
        color = tuple(float(v) for v in rng.uniform(20, 90, 3))
    else:  # hand: an ellipse reaching in
        cx = along * w if edge in (0, 1) else (0 if edge == 2 else w)
        cy = along * h if edge in (2, 3) else (0 if edge == 0 else h)
        ax = (int(rng.uniform(0.1, 0.25) * w), int(depth * h))
        cv2.ellipse(mask, (int(cx), int(cy)), ax, float(rng.uniform(0, 180)), 0, 360, 255, -1)
        skin = np.array([110.0, 150.0, 210.0]) * rng.uniform(0.5, 1.1)
        color = tuple(float(v) for v in skin)
    return mask, color


def _motion_blur(img: np.ndarray, length: float, angle: float) -> np.ndarray:
    k = int(math.ceil(length)) | 1
    kernel = np.zeros((k, k), np.float32)
    c = k // 2
    dx, dy = math.cos(angle) * length / 2, math.sin(angle) * length / 2
    cv2.line(kernel, (int(c - dx), int(c - dy)), (int(c + dx), int(c + dy)), 1.0, 1, cv2.LINE_AA)
    kernel /= max(float(kernel.sum()), 1e-6)
    return cv2.filter2D(img, -1, kernel)


class SynthRenderer:
    """Renders labelled images; deterministic for a given (seed, index).

    Usage (an illustration, not run)::

            synth = SynthRenderer(load_scene("sim/default.toml"), load_randomisation(...))
            s = synth.sample(seed=1, index=0)
            s.image.shape
            (240, 320, 3)
    """

    def __init__(
        self, scene: Scene, rand: Randomisation, camera: CameraModel | None = None
    ) -> None:
        self.scene = scene
        self.rand = rand
        self.camera = camera or load_camera(sim_camera_path())
        self.renderer = Renderer(self.camera)
        self._scenes: dict[int, Scene] = {}
        # sensor pixel -> ideal-canvas pixel (the renderer's own distortion map), and the
        # canvas region the sensor sees (the sensor's border mapped into the canvas)
        self._mx, self._my = self.renderer.sensor_to_canvas
        cw, ch = self.renderer.canvas_size
        self._mask = np.zeros((ch, cw), np.uint8)
        # Sensor pixels past the lens model's fold see no ray of the model (the renderer
        # fills them somehow); labels use only the pixels the model images.
        h, w = self._mx.shape
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        xy = self.camera.normalize(np.column_stack([u.ravel(), v.ravel()]))
        self._valid = np.isfinite(xy).all(axis=1).reshape(h, w)
        self._footprint = np.zeros((ch, cw), np.uint8)
        cols = np.clip(np.round(self._mx[self._valid]).astype(int), 0, cw - 1)
        rows = np.clip(np.round(self._my[self._valid]).astype(int), 0, ch - 1)
        self._footprint[rows, cols] = 255
        self._footprint = cv2.morphologyEx(  # type: ignore[assignment]  # cv2 stubs widen the dtype
            self._footprint, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)
        )
        self.lighting = LightingSpec(
            intensity=rand.intensity,
            color_jitter=rand.color_cast,
            gradient=rand.gradient,
            noise_sigma=rand.noise_sigma,
            blur_sigma=rand.blur_sigma,
        )

    @property
    def classes(self) -> tuple[str, ...]:
        return self.scene.classes

    def _world(self, rng: np.random.Generator) -> World:
        r = self.rand
        n = int(rng.integers(r.block_count[0], r.block_count[1] + 1))
        while True:
            if n not in self._scenes:
                self._scenes[n] = replace(
                    self.scene,
                    block_count=(n, n),
                    region_x=r.region_x,
                    region_y=r.region_y,
                    yaw_deg=r.yaw_deg,
                )
            try:
                world = make_world(self._scenes[n], int(rng.integers(1 << 31)))
                break
            except PlacementError:
                n -= 1
        world.scene = self.scene  # the renderer caches the table texture per scene
        return world

    def _pose(self, rng: np.random.Generator, world: World) -> np.ndarray:
        r = self.rand
        if world.blocks and rng.random() < r.approach_fraction:
            b = world.blocks[int(rng.integers(len(world.blocks)))]
            h = float(rng.uniform(*r.approach_height))
            x, y, z = b.T_world_block[:3, 3]
            off = rng.uniform(-r.approach_offset, r.approach_offset, 2) * h
            yaw = float(rng.uniform(-math.pi, math.pi))
            T = camera_down(x + off[0], y + off[1], z + h, yaw)
        else:
            eye = np.array(SURVEY_EYE) + rng.uniform(-1, 1, 3) * r.survey_jitter
            T = camera_down(*eye, float(rng.uniform(-0.35, 0.35)))  # type: ignore[call-arg]  # eye has 3 elements
        return _tilt(T, rng, r.tilt_deg)

    def sample(self, seed: int, index: int) -> Sample:
        """Render the labelled image number ``index`` of the dataset drawn with ``seed``."""
        rng = np.random.default_rng([seed, index])
        r = self.rand
        world = self._world(rng)
        if rng.random() < r.table_texture_p:
            world.props.append(random_surface(rng, self.scene))
        n_props = int(rng.integers(r.distractors[0], r.distractors[1] + 1))
        pad = 0.08
        world.props.extend(
            p
            for p in random_props(
                rng,
                n_props,
                (r.region_x[0] - pad, r.region_x[1] + pad),
                (r.region_y[0] - pad, r.region_y[1] + pad),
                r.red_distractor_p,
                self.scene.block_side,
            )
            if not near_block(p, world)
        )
        T_wc = self._pose(rng, world)
        lighting = Lighting.sample(self.lighting, rng)
        img, truth = self.renderer.render(world, T_wc, lighting)
        h, w = img.shape[:2]
        occ = None
        if rng.random() < r.occluder_p:
            occ, color = _occluder(rng, w, h)
            img[occ > 0] = np.clip(np.array(color) * rng.uniform(0.8, 1.2), 0, 255).astype(np.uint8)
        mb = float(rng.uniform(*r.motion_blur_px))
        if mb >= 1.5:
            img = _motion_blur(img, mb, float(rng.uniform(0, math.pi)))
        sat = float(rng.uniform(*r.saturation))
        if rng.random() < r.greyscale_p:
            img = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        elif abs(sat - 1.0) > 0.02:
            hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.float32)
            hsv[..., 1] = np.clip(hsv[..., 1] * sat, 0, 255)
            img = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)
        sw, sh = r.image_size
        if (sw, sh) != (w, h):
            img = cv2.resize(img, (sw, sh), interpolation=cv2.INTER_AREA)
        q = int(rng.integers(r.jpeg_quality[0], r.jpeg_quality[1] + 1))
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, q])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        jpeg = buf.tobytes()
        image = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        boxes, labels, ignore, visible, glyph = [], [], [], [], []
        sx, sy = sw / w, sh / h
        for bt, blk in zip(truth.blocks, world.blocks, strict=True):
            found = self._silhouette(bt.T_camera_block, blk.corners_block(), occ)
            if found is None:
                continue
            (x0, y0, x1, y1), vis = found
            g = self._silhouette(bt.T_camera_block, blk.glyph_corners_block(), occ)
            gvis = 0.0 if g is None else g[1]
            box = (x0 * sx, y0 * sy, x1 * sx, y1 * sy)
            boxes.append(box)
            labels.append(bt.label)
            visible.append(vis)
            glyph.append(gvis)
            ignore.append(label_ignored(box, vis, gvis, r))
        return Sample(
            image=image,  # type: ignore[arg-type]  # cv2 stubs: image is set above
            jpeg=jpeg,
            boxes=np.array(boxes, float).reshape(-1, 4),
            labels=labels,
            ignore=np.array(ignore, bool),
            visible=np.array(visible, float),
            glyph_visible=np.array(glyph, float),
        )

    def _silhouette(
        self, T_cb: np.ndarray, corners_b: np.ndarray, occ: np.ndarray | None
    ) -> tuple[tuple[float, float, float, float], float] | None:
        """The block's box in the 640x480 frame and the share of its outline in view.

        The cube's outline is filled in the renderer's ideal pinhole canvas and resampled
        through the same distortion map as the frame, so blocks near the image corners
        (past the lens model's fold, where corners do not project) still get their box.

        Returns:
            ((x0, y0, x1, y1) px with pixel edges at half-integers, visible fraction), or
            None when the block is not in view.
        """
        P = transform_points(T_cb, corners_b)
        if np.any(P[:, 2] < 0.01):
            return None
        p = P @ self.renderer.K_ideal.T
        hull = cv2.convexHull(np.asarray(p[:, :2] / p[:, 2:3], np.float32)).reshape(-1, 2)
        cw, ch = self.renderer.canvas_size
        x0, y0 = np.maximum(np.floor(hull.min(axis=0)).astype(int) - 1, 0)
        x1, y1 = np.minimum(np.ceil(hull.max(axis=0)).astype(int) + 2, [cw, ch])
        if x1 <= x0 or y1 <= y0:
            return None
        self._mask[:] = 0
        cv2.fillConvexPoly(self._mask, np.round(hull * 16).astype(np.int32), 255, cv2.LINE_8, 4)
        roi = self._mask[y0:y1, x0:x1]
        full = int(np.count_nonzero(roi))
        if full == 0:
            return None
        seen = int(np.count_nonzero(roi & self._footprint[y0:y1, x0:x1]))
        if seen == 0:
            return None
        sensor = (cv2.remap(self._mask, self._mx, self._my, cv2.INTER_LINEAR) >= 128) & self._valid
        ys, xs = np.nonzero(sensor)
        if len(xs) == 0:
            return None
        frac = seen / full
        if occ is not None:
            frac *= 1.0 - int(np.count_nonzero(occ[ys, xs])) / len(xs)
        box = (xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5)
        w, h = self.camera.width, self.camera.height
        box = (max(box[0], 0.0), max(box[1], 0.0), min(box[2], w), min(box[3], h))
        return (float(box[0]), float(box[1]), float(box[2]), float(box[3])), frac


def near_block(prop: object, world: World) -> bool:
    """A blank cube too close to a block would overlap it (props are drawn beneath)."""
    c = getattr(prop, "center", None)
    if c is None:
        return False
    for b in world.blocks:
        d = math.hypot(c[0] - b.T_world_block[0, 3], c[1] - b.T_world_block[1, 3])
        if d < 1.6 * b.side:
            return True
    return False
