"""``picker bench fiducials``: extraction time and centroid accuracy against ground truth.

Frames come from the simulated rig with the scene's lighting, noise and blur: half from
jittered survey poses (many blocks, fiducials ~17-20 px), half from a camera 0.08-0.22 m
above a random block, turned by a random yaw (the servoing range, fiducials up to ~50 px).
Extraction is given the camera model, as :func:`picker.fiducials.find_squares` gives it, so
centroids are corrected for lens distortion; accuracy is reported over the whole image and
separately for its outer fifth (:func:`in_border`), where distortion is strongest. Beside the time,
one full-frame HSV threshold + connected components on the same frame is timed
(:func:`picker.bench.baseline.hsv_components`), and their ratio travels between machines.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from picker.bench.baseline import hsv_components
from picker.camera import CameraModel
from picker.fiducials import Blob, FiducialConfig, extract_blobs, load_config
from picker.poses import camera_down
from picker.rigs.open import open_sim_rig
from picker.rigs.sim import SimRig
from picker.rigs.spec import RigSpec
from picker.sim.render import FrameTruth, Lighting
from picker.sim.world import World

#: A detected centroid further than this from a true centre is not that fiducial.
MATCH_RADIUS_PX = 2.0
#: The border region: this fraction of the image's width (height) on each side.
BORDER_FRACTION = 0.2


def sample_views(
    rig: SimRig, frames: int, rng: np.random.Generator
) -> Iterator[tuple[np.ndarray, FrameTruth]]:
    """Render ``frames`` views: even frames near the survey pose, odd ones close to a block.

    Yields:
        (image BGR uint8 H x W x 3, ground truth) per frame.

    Example:
        >>> rig = open_sim_rig(RigSpec(path=None), 0)
        >>> image, truth = next(sample_views(rig, 1, np.random.default_rng(0)))
        >>> image.shape
        (480, 640, 3)
    """
    renderer = rig.camera.renderer
    for i in range(frames):
        lighting = Lighting.sample(rig.scene.lighting, rng)
        if i % 2 == 0:
            q = rig.model.clamp(rig.q_survey + rng.normal(0.0, 0.05, rig.q_survey.shape))
            T = rig.world.T_world_base @ rig.model.fk(q, "camera")
        else:
            b = rig.world.blocks[int(rng.integers(len(rig.world.blocks)))]
            h = float(rng.uniform(0.08, 0.22))
            x, y, z = b.T_world_block[:3, 3]
            off = rng.uniform(-0.2, 0.2, 2) * h  # keeps the block well inside the view
            T = camera_down(x + off[0], y + off[1], z + h, float(rng.uniform(-math.pi, math.pi)))
        image, truth = renderer.render(rig.world, T, lighting)
        yield image, truth


def eligible_fiducials(truth: FrameTruth, world: World, camera: CameraModel) -> np.ndarray:
    """True centres (N x 2) of fiducials whose whole square is visible in the image.

    Truth marks a fiducial visible by its centre; a square whose edge the image border
    cuts has no full-square centroid to compare with, so those near the border are left out.

    Example: see :func:`match_errors`.
    """
    out = []
    for bt, blk in zip(truth.blocks, world.blocks, strict=True):
        z = bt.T_camera_block[2, 3]
        if not bt.fiducials_visible.any() or z <= 0:
            continue
        half_diag_px = camera.fx * blk.fiducial_side / math.sqrt(2) / z
        m = half_diag_px + 2.0
        for p, vis in zip(bt.fiducials_px, bt.fiducials_visible, strict=True):
            if vis and m <= p[0] <= camera.width - 1 - m and m <= p[1] <= camera.height - 1 - m:
                out.append(p)
    return np.array(out, float).reshape(-1, 2)


def all_fiducials(truth: FrameTruth) -> np.ndarray:
    """Every block's projected fiducial centres that exist (N x 2), visible or not.

    Example: see :func:`match_errors`.
    """
    f = np.vstack([b.fiducials_px for b in truth.blocks]).reshape(-1, 2)
    return f[np.isfinite(f).all(axis=1)]


def match_errors(blobs: Sequence[Blob], truth_px: np.ndarray) -> np.ndarray:
    """Errors (detected - true, M x 2) of the blob nearest each true centre, for the true
    centres that have a blob within :data:`MATCH_RADIUS_PX`.

    Example:
        >>> rig = open_sim_rig(RigSpec(path=None), 0)
        >>> image, truth = next(sample_views(rig, 1, np.random.default_rng(0)))
        >>> true_px = eligible_fiducials(truth, rig.world, rig.camera.model)  # N x 2
        >>> blobs = extract_blobs(image, load_config(), camera=rig.camera.model)
        >>> e = match_errors(blobs, true_px)
        >>> len(e) == len(true_px), float(np.sqrt((e**2).sum(axis=1).mean())) < 0.1
        (True, True)
        >>> count_unmatched(blobs, all_fiducials(truth))
        0
    """
    if not len(blobs) or not len(truth_px):
        return np.zeros((0, 2))
    P = np.array([b.centroid_px for b in blobs])
    d = np.linalg.norm(truth_px[:, None, :] - P[None, :, :], axis=-1)
    j = d.argmin(axis=1)
    hit = d[np.arange(len(truth_px)), j] <= MATCH_RADIUS_PX
    return P[j[hit]] - truth_px[hit]


def count_unmatched(blobs: Sequence[Blob], truth_px: np.ndarray) -> int:
    """Blobs further than :data:`MATCH_RADIUS_PX` from every true centre in ``truth_px``.

    Example: see :func:`match_errors`.
    """
    if not len(blobs):
        return 0
    P = np.array([b.centroid_px for b in blobs])
    if not len(truth_px):
        return len(P)
    d = np.linalg.norm(truth_px[:, None, :] - P[None, :, :], axis=-1)
    return int((d.min(axis=0) > MATCH_RADIUS_PX).sum())


def in_border(px: np.ndarray, width: int, height: int) -> np.ndarray:
    """Whether pixels lie in the image's outer fifth on any side (N bool).

    ``u < 0.2 W or u > 0.8 W or v < 0.2 H or v > 0.8 H`` (:data:`BORDER_FRACTION`): where
    the sim camera's distortion bends a fiducial most; the rest is the centre region.

    Example:
        >>> in_border(np.array([[320.0, 240.0], [100.0, 240.0], [320.0, 390.0]]), 640, 480)
        array([False,  True,  True])
    """
    u, v = px[:, 0], px[:, 1]
    f = BORDER_FRACTION
    return (u < f * width) | (u > (1 - f) * width) | (v < f * height) | (v > (1 - f) * height)


def _rms(e: np.ndarray) -> float | None:
    """RMS length of M x 2 errors [px], rounded for the JSON; None for none."""
    return round(float(np.sqrt((e**2).sum(axis=1).mean())), 4) if len(e) else None


def bench_fiducials(
    frames: int = 200,
    seed: int = 0,
    scene: str | Path | None = None,
    cfg: FiducialConfig | None = None,
    warmup: int = 5,
    undistort: bool = True,
) -> dict:
    """Time :func:`extract_blobs` on full 640x480 frames and score its centroids.

    Args:
        frames: views to render (:func:`sample_views`).
        seed: the world and the views.
        scene: scene file (None: ``sim/default.toml``).
        cfg: fiducial thresholds (None: ``calibration/fiducials.toml``).
        warmup: frames extracted first, untimed.
        undistort: give extraction the camera model (the distortion-corrected centroids,
            as :func:`~picker.fiducials.find_squares` uses them); False measures the plain
            pixel centroids.

    Returns:
        JSON-ready dict: ``frames``, ``extract_ms_median``, ``extract_ms_p95``,
        ``centroid_rms_px`` (over detected fiducials), ``centroid_max_px``,
        ``detected_fraction`` (of fully visible fiducials), ``fiducials`` (their count),
        ``unmatched_blobs`` (blobs at no block's fiducial: false positives), ``centroid``
        (the method in the config), ``centroid_rms_px_centre`` and
        ``centroid_rms_px_border`` (true centres inside / in the outer fifth,
        :func:`in_border`), ``baseline_ms_median`` (one full-frame HSV threshold +
        connected components on the same frames, timed right after each extraction),
        ``extract_ratio`` (``extract_ms_median / baseline_ms_median``), ``baseline`` (what
        the baseline is) and ``undistort``.

    Example:
        >>> out = bench_fiducials(frames=4)
        >>> out["centroid_rms_px"] < 0.1, out["extract_ratio"] > 1
        (True, True)
    """
    cfg = cfg or load_config()
    rig = open_sim_rig(RigSpec(path=None, scene=None if scene is None else Path(scene)), seed)
    rng = np.random.default_rng(seed)
    camera = rig.camera.model
    views = list(sample_views(rig, frames, rng))
    run = _extract_and_score(views, rig, cfg, camera if undistort else None, warmup)
    ms = np.array(run.times) * 1e3
    base_ms = float(np.median(run.base)) * 1e3
    e = np.vstack(run.errs)
    r = np.linalg.norm(e, axis=1)
    return {
        "frames": frames,
        "extract_ms_median": round(float(np.median(ms)), 3),
        "extract_ms_p95": round(float(np.percentile(ms, 95)), 3),
        "centroid_rms_px": _rms(e),
        "centroid_max_px": round(float(r.max()), 4) if len(r) else None,
        "detected_fraction": round(len(e) / run.n_true, 4) if run.n_true else None,
        "fiducials": run.n_true,
        "unmatched_blobs": run.unmatched,
        "centroid": cfg.centroid,
        "centroid_rms_px_centre": _rms(np.vstack(run.centre)),
        "centroid_rms_px_border": _rms(np.vstack(run.border)),
        "baseline_ms_median": round(base_ms, 3),
        "extract_ratio": round(float(np.median(ms)) / base_ms, 3),
        "baseline": "full-frame HSV threshold + connected components, same frames",
        "undistort": undistort,
    }


@dataclass
class _Run:
    """Per-frame timings [s] and centroid errors (M x 2 px) of one bench run."""

    times: list[float] = field(default_factory=list)
    base: list[float] = field(default_factory=list)
    errs: list[np.ndarray] = field(default_factory=list)
    centre: list[np.ndarray] = field(default_factory=list)
    border: list[np.ndarray] = field(default_factory=list)
    n_true: int = 0
    unmatched: int = 0


def _extract_and_score(
    views: list[tuple[np.ndarray, FrameTruth]],
    rig: SimRig,
    cfg: FiducialConfig,
    model: CameraModel | None,
    warmup: int,
) -> _Run:
    """Extract every view (timed, the baseline right after) and score against the truth."""
    camera = rig.camera.model
    run = _Run()
    for image, _ in views[:warmup]:
        extract_blobs(image, cfg, camera=model)
        hsv_components(image)
    for image, truth in views:
        t0 = time.perf_counter()
        blobs = extract_blobs(image, cfg, camera=model)
        t1 = time.perf_counter()
        hsv_components(image)
        t2 = time.perf_counter()
        run.times.append(t1 - t0)
        run.base.append(t2 - t1)
        true_px = eligible_fiducials(truth, rig.world, camera)
        border = in_border(true_px, camera.width, camera.height)
        run.errs.append(match_errors(blobs, true_px))
        run.centre.append(match_errors(blobs, true_px[~border]))
        run.border.append(match_errors(blobs, true_px[border]))
        run.n_true += len(true_px)
        run.unmatched += count_unmatched(blobs, all_fiducials(truth))
    return run
