"""``picker bench fiducials``: extraction time and centroid accuracy against ground truth.

Frames come from the simulated rig with the scene's lighting, noise and blur: half from
jittered survey poses (many blocks, fiducials ~17-20 px), half from a camera 0.08-0.22 m
above a random block, turned by a random yaw (the servoing range, fiducials up to ~50 px).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from picker.camera import CameraModel
from picker.fiducials import Blob, FiducialConfig, extract_blobs, load_config
from picker.poses import camera_down
from picker.rigs.sim import SimRig, make_rig
from picker.sim.render import FrameTruth, Lighting
from picker.sim.world import World

#: A detected centroid further than this from a true centre is not that fiducial.
MATCH_RADIUS_PX = 2.0


def sample_views(
    rig: SimRig, frames: int, rng: np.random.Generator
) -> Iterator[tuple[np.ndarray, FrameTruth]]:
    """Render ``frames`` views: even frames near the survey pose, odd ones close to a block.

    Yields:
        (image BGR uint8 H x W x 3, ground truth) per frame.

    Example:
        >>> rig = make_rig(None, 0)
        >>> image, truth = next(sample_views(rig, 1, np.random.default_rng(0)))
    """
    renderer = rig.camera._renderer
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

    Example:
        >>> true_px = eligible_fiducials(truth, rig.world, rig.camera.model)  # N x 2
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

    Example:
        >>> all_fiducials(truth).shape[1]
        2
    """
    f = np.vstack([b.fiducials_px for b in truth.blocks]).reshape(-1, 2)
    return f[np.isfinite(f).all(axis=1)]


def match_errors(blobs: Sequence[Blob], truth_px: np.ndarray) -> np.ndarray:
    """Errors (detected - true, M x 2) of the blob nearest each true centre, for the true
    centres that have a blob within :data:`MATCH_RADIUS_PX`.

    Example:
        >>> e = match_errors(extract_blobs(image, cfg), true_px)
        >>> rms_px = float(np.sqrt((e**2).sum(axis=1).mean()))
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

    Example:
        >>> count_unmatched(blobs, all_fiducials(truth))
        0
    """
    if not len(blobs):
        return 0
    P = np.array([b.centroid_px for b in blobs])
    if not len(truth_px):
        return len(P)
    d = np.linalg.norm(truth_px[:, None, :] - P[None, :, :], axis=-1)
    return int((d.min(axis=0) > MATCH_RADIUS_PX).sum())


def bench_fiducials(
    frames: int = 200,
    seed: int = 0,
    scene: str | Path | None = None,
    cfg: FiducialConfig | None = None,
    warmup: int = 5,
) -> dict:
    """Time :func:`extract_blobs` on full 640x480 frames and score its centroids.

    Returns:
        JSON-ready dict: ``frames``, ``extract_ms_median``, ``extract_ms_p95``,
        ``centroid_rms_px`` (over detected fiducials), ``centroid_max_px``,
        ``detected_fraction`` (of fully visible fiducials), ``fiducials`` (their count),
        ``unmatched_blobs`` (blobs at no block's fiducial: false positives) and
        ``centroid`` (the method in the config).

    Example:
        >>> bench_fiducials(frames=20)["centroid_rms_px"] < 0.3
        True
    """
    cfg = cfg or load_config()
    rig = make_rig(scene, seed)
    rng = np.random.default_rng(seed)
    times, errs = [], []
    n_true = unmatched = 0
    views = list(sample_views(rig, frames, rng))
    camera = rig.camera.model
    for image, _ in views[:warmup]:
        extract_blobs(image, cfg, camera=camera)
    for image, truth in views:
        t0 = time.perf_counter()
        blobs = extract_blobs(image, cfg, camera=camera)
        times.append(time.perf_counter() - t0)
        true_px = eligible_fiducials(truth, rig.world, rig.camera.model)
        errs.append(match_errors(blobs, true_px))
        n_true += len(true_px)
        unmatched += count_unmatched(blobs, all_fiducials(truth))
    ms = np.array(times) * 1e3
    e = np.vstack(errs)
    r = np.linalg.norm(e, axis=1)
    return {
        "frames": frames,
        "extract_ms_median": round(float(np.median(ms)), 3),
        "extract_ms_p95": round(float(np.percentile(ms, 95)), 3),
        "centroid_rms_px": round(float(np.sqrt((r**2).mean())), 4) if len(r) else None,
        "centroid_max_px": round(float(r.max()), 4) if len(r) else None,
        "detected_fraction": round(len(e) / n_true, 4) if n_true else None,
        "fiducials": n_true,
        "unmatched_blobs": unmatched,
        "centroid": cfg.centroid,
    }
