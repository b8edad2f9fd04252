"""``picker bench render``: how long the renderer takes per frame."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from picker.bench.baseline import remap_ms
from picker.rigs.open import open_sim_rig
from picker.rigs.spec import RigSpec
from picker.sim.render import Lighting


def bench_render(
    frames: int = 200, seed: int = 0, scene: str | None = None, warmup: int = 5
) -> dict:
    """Render ``frames`` frames from jittered survey poses; median and p95 wall time per frame.

    The jitter (a few cm, a few degrees) keeps the block layout on screen changing, and the
    lighting (noise, blur, gradient) is drawn per frame as in normal use. The baseline:
    one ``cv2.remap`` of a rendered frame through float maps (``render_ratio``).
    """
    rig = open_sim_rig(RigSpec(path=None, scene=None if scene is None else Path(scene)), seed)
    rng = np.random.default_rng(seed)
    renderer = rig.camera.renderer
    q0 = rig.q_home
    times = []
    last = None
    for i in range(frames + warmup):
        q = q0 + rng.normal(0.0, 0.05, q0.shape)
        T = rig.world.T_world_base @ rig.model.fk(rig.model.clamp(q), "camera")
        lighting = Lighting.sample(rig.scene.lighting, rng)
        t0 = time.perf_counter()
        last, _ = renderer.render(rig.world, T, lighting)
        dt = time.perf_counter() - t0
        if i >= warmup:
            times.append(dt)
    ms = np.array(times) * 1e3
    assert last is not None
    base = float(np.median(remap_ms(last, n=max(frames // 2, 20))))
    return {
        "frames": frames,
        "image_size": [rig.camera.model.width, rig.camera.model.height],
        "blocks": len(rig.world.blocks),
        "render_ms_median": round(float(np.median(ms)), 3),
        "render_ms_p95": round(float(np.percentile(ms, 95)), 3),
        "baseline_ms_median": round(base, 3),
        "render_ratio": round(float(np.median(ms)) / base, 3),
        "baseline": "one cv2.remap of a 640x480 BGR frame through float maps",
    }
