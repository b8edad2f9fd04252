"""``picker bench detector``: our detector's CPU latency per 640x480 frame, against
torchvision's stock ``fasterrcnn_mobilenet_v3_large_320_fpn`` (random weights, nothing
downloaded) timed on the same frames in the same run."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch


def _frames(n: int, seed: int) -> list[np.ndarray]:
    """Rendered 640x480 frames of the default scene (randomisation on, full resolution)."""
    from dataclasses import replace

    from picker.detection.config import load_randomisation
    from picker.detection.synth import SynthRenderer
    from picker.paths import default_scene_path
    from picker.sim.scene import load_scene

    path = default_scene_path()
    rand = replace(load_randomisation(path), image_size=(640, 480))
    synth = SynthRenderer(load_scene(path), rand)
    return [synth.sample(seed, i).image for i in range(n)]


def _ms(fn, frame: np.ndarray) -> float:
    t0 = time.perf_counter()
    fn(frame)
    return (time.perf_counter() - t0) * 1e3


def bench_detector(
    weights: str | Path = "models/blocks", frames: int = 40, threads: int = 1, seed: int = 0
) -> dict:
    """Median and p95 wall time per 640x480 frame, ours and the baseline's, CPU.

    Ours is the whole :meth:`Detector.detect` (resize, network, NMS, the class stage on
    every box); the baseline is the torchvision model called on the frame as a tensor (its
    own transform resizes it to 320 on the short side). Frames alternate between the two
    models, so load changes on a shared machine hit both alike.

    Returns:
        JSON-ready dict: ``frames``, ``threads``, ``latency_ms_median``,
        ``latency_ms_p95``, ``baseline_ms_median``, ``baseline_ms_p95``, ``latency_ratio``
        (our median / the baseline's).
    """
    from torchvision.models.detection import fasterrcnn_mobilenet_v3_large_320_fpn

    from picker.detection.detector import Detector

    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    det = Detector.load(weights)
    base = fasterrcnn_mobilenet_v3_large_320_fpn(weights=None, weights_backbone=None).eval()
    imgs = _frames(frames, seed)

    @torch.no_grad()
    def baseline(img: np.ndarray) -> None:
        t = torch.from_numpy(np.ascontiguousarray(img[:, :, ::-1])).permute(2, 0, 1)
        base([t.float().div_(255.0)])

    ours_ms, base_ms = [], []
    for f in imgs[:3]:
        det.detect(f)
        baseline(f)
    for f in imgs:
        ours_ms.append(_ms(det.detect, f))
        base_ms.append(_ms(baseline, f))
    ours, ref = np.array(ours_ms), np.array(base_ms)
    return {
        "frames": frames,
        "threads": threads,
        "image_size": [int(imgs[0].shape[1]), int(imgs[0].shape[0])],
        "latency_ms_median": round(float(np.median(ours)), 2),
        "latency_ms_p95": round(float(np.percentile(ours, 95)), 2),
        "baseline": "torchvision fasterrcnn_mobilenet_v3_large_320_fpn (random weights)",
        "baseline_ms_median": round(float(np.median(ref)), 2),
        "baseline_ms_p95": round(float(np.percentile(ref, 95)), 2),
        "latency_ratio": round(float(np.median(ours) / np.median(ref)), 3),
    }
