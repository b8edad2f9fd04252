"""``picker bench track --target block``: the arm's camera tracks a block on a moving table.

One block on the scene's table (default ``sim/turntable.toml``; ``sim/belt.toml``: a belt)
moves at ``speed`` [m/s], the block's own speed: on a turntable the disc turns so that a
block :data:`BLOCK_RADIUS_M` from its centre moves at ``speed`` (it starts at a random angle),
on a belt the belt runs at ``speed`` (the block starts at the region's near edge, and the
run must end before it reaches the end stop). The camera is sent above where the block will
be (:func:`picker.task.moving.solve_on_arrival`) and the task's tracking aligner follows it
for ``duration`` s (:func:`picker.task.moving.tracking_config`, with the law asked for built
as :func:`~picker.task.moving.tracking_law` builds it, the block's turn followed on a 4-joint
arm: :func:`~picker.task.moving.follow_rotation`), never stopped by being aligned.

As in ``bench pick`` the controller believes perturbed intrinsics and camera mount
(:data:`picker.bench.trials.BENCH_PERTURBATION`) and sees 0.3 px noise on each corner. The
error of a cycle is the RMS over the 4 corners, as found in the image before that noise
(and turned to s*'s rotation where the turn is followed), of their distance to s*. The same
starts are run with the proportional law (``ibvs``) as the baseline; the figures are those of
:mod:`picker.bench.track` (``tracking_rms_px``, ``lag_px`` over the last third of the run,
``success_rate``: the block kept in view and ``lag_px <= tol_px``, ``lag_ratio``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from picker.bench.align import BENCH_NOISE_PX
from picker.bench.track import BASELINE_LAW, TrackRun
from picker.bench.trials import BENCH_PERTURBATION, pixel_noise, with_perturbed_beliefs
from picker.errors import PickerError
from picker.paths import data_path
from picker.sim.scene import Scene, at_speed, load_scene
from picker.sim.world import block_pose
from picker.task.alignment import task_align_config
from picker.task.config import Table, TaskConfig
from picker.task.motion import Mover
from picker.task.moving import (
    TableClock,
    derotated,
    follow_rotation,
    solve_on_arrival,
    tracking_config,
    tracking_law,
)
from picker.task.targeting import choose_near
from picker.visual_servo.align import Aligner, AlignOutcome

__all__ = ["BLOCK_RADIUS_M", "DEFAULT_SCENE", "bench_track_block", "block_track_run"]

DEFAULT_SCENE = data_path("sim", "turntable.toml")
#: Where a turntable's block rides [m from its centre]: well on the disc, in every arm's reach.
BLOCK_RADIUS_M = 0.06
#: The fastest block [m/s]: a desk table's (scene speeds stop at 0.5 m/s at a rim of 0.085 m).
MAX_SPEED_M_S = 0.3


def _start(
    scene: Scene, speed: float, duration: float, rng: np.random.Generator
) -> tuple[Scene, np.ndarray]:
    """The scene moving the block at ``speed``, and where the block starts (x, y) [m]."""
    m = scene.motion
    if m is None:
        raise PickerError(f"{scene.path}: the table stands still (no [motion] to track on)")
    if m.kind == "turntable":
        scene = at_speed(scene, speed * m.radius / BLOCK_RADIUS_M)  # the rim's speed
        a = rng.uniform(-math.pi, math.pi)
        xy = np.array(m.centre) + BLOCK_RADIUS_M * np.array([math.cos(a), math.sin(a)])
        return replace(scene, block_count=(1, 1)), xy
    scene = at_speed(scene, speed)
    x0 = scene.region_x[0]
    end = scene.motion.end  # type: ignore[union-attr]
    # the approach takes about 2 s: the block must not reach the end stop while tracked
    if x0 + speed * (duration + 2.0) > end:
        raise PickerError(
            f"{scene.path}: --speed {speed} for --duration {duration} carries the block from "
            f"x = {x0} m past the belt's end stop at {end:.3f} m"
        )
    return replace(scene, block_count=(1, 1)), np.array([x0, 0.0])


def block_track_run(
    scene: Scene,
    law: str,
    speed: float,
    duration: float,
    arm: str | None,
    seed: int,
    noise_px: float = BENCH_NOISE_PX,
) -> TrackRun:
    """One block tracked for ``duration`` [s] by ``law`` (module docstring), drawn from
    ``seed`` (the start, the controller's model errors, the pixel noise of sigma
    ``noise_px``)."""
    from picker.rigs.checks import rig_parts
    from picker.rigs.open import open_sim_rig

    rng = np.random.default_rng(seed + 9_000_001)
    scene, xy = _start(scene, speed, duration, rng)
    parts = rig_parts("sim", scene, seed, arm=arm)
    rig = open_sim_rig(with_perturbed_beliefs(parts, BENCH_PERTURBATION, rng))
    with rig:
        b = rig.world.blocks[0]
        b.T_world_block = block_pose(float(xy[0]), float(xy[1]), 0.0, b.side)
        table, cfg = Table.from_scene(scene), TaskConfig(moving_law=law)
        clock = TableClock(table.motion)
        t0, mover = rig.clock.now(), Mover(rig, cfg)
        q = solve_on_arrival(
            mover, rig.servo_map, t0, lambda t: clock.at(xy, t0, t),
            table.block_side + cfg.approach_height, rig.arm.read_positions(), True,
        )  # fmt: skip
        mover.move(q, "above the block")
        acfg = replace(tracking_config(task_align_config(table, cfg), cfg), tol_px=-1.0)
        errors: list[float] = []
        noise = pixel_noise(noise_px, rng)
        turns = clock.turns and not rig.model.has_wrist_roll

        def measure(px: np.ndarray) -> np.ndarray:  # the error before the noise
            s_star = aligner._loop.desired.pixels_px if aligner._loop is not None else None
            if s_star is not None and np.all(np.isfinite(s_star)):
                seen = derotated(px, s_star) if turns else px
                errors.append(float(np.sqrt(np.mean(np.sum((seen - s_star) ** 2, axis=1)))))
            return noise(px)

        aligner = Aligner.from_rig(rig, replace(acfg, timeout_s=duration), measure=measure)
        aligner.law = tracking_law(aligner)
        if turns:
            follow_rotation(aligner)
        p = clock.at(xy, t0, rig.clock.now())
        where = (float(p[0]), float(p[1]))
        q_now = rig.arm.read_positions()
        r = aligner.run(choose_near(rig.model, rig.camera_model, q_now, where, table.block_side))
    kept = r.outcome is AlignOutcome.TIMEOUT  # ran its time, the block in view throughout
    return TrackRun(np.array(errors if errors else [math.inf]), kept)


def bench_track_block(
    law: str,
    *,
    speed: float = 0.01,
    trials: int = 3,
    seed: int = 0,
    scene: str | Path | None = None,
    arm: str | None = None,
    duration: float = 6.0,
    tol_px: float = 1.0,
    noise_px: float = BENCH_NOISE_PX,
) -> dict[str, Any]:
    """The figures of ``law`` and of the proportional baseline on a moving block (module
    docstring): ``speed`` the block's [m/s], ``duration`` each trial's [s], ``tol_px`` the
    steady-state error a successful trial stays within, ``noise_px`` the pixel noise."""
    if not 0 < speed <= MAX_SPEED_M_S:
        raise PickerError(f"--speed {speed}: a moving block needs 0 < V <= {MAX_SPEED_M_S} m/s")
    base_scene = load_scene(scene or DEFAULT_SCENE)
    if base_scene.motion is None:
        raise PickerError(f"{base_scene.path}: the table stands still (no [motion] to track on)")
    runs, base = (
        [block_track_run(base_scene, name, speed, duration, arm, seed + i, noise_px)
         for i in range(trials)]
        for name in (law, BASELINE_LAW)
    )  # fmt: skip

    def med(values: list[float]) -> float:
        return float(np.median(values))

    lag, rms = med([r.lag_px for r in runs]), med([r.rms_px for r in runs])
    base_lag, base_rms = med([r.lag_px for r in base]), med([r.rms_px for r in base])
    return {
        "target": "block",
        "scene": base_scene.path.name,
        "table": base_scene.motion.kind,
        "arm": arm or base_scene.arm,
        "law": law,
        "speed_m_s": speed,
        "trials": trials,
        "duration_s": duration,
        "tracking_rms_px": round(rms, 4),
        "lag_px": round(lag, 6),
        "success_rate": round(float(np.mean([r.kept and r.lag_px <= tol_px for r in runs])), 4),
        "tol_px": tol_px,
        "pixel_noise_px": noise_px,
        "perturbation": "bench pick's (intrinsics 3 %, camera mount 3 mm and 2 deg)",
        "baseline": f"{BASELINE_LAW} (proportional, the aligner's gain), same starts",
        "baseline_tracking_rms_px": round(base_rms, 4),
        "baseline_lag_px": round(base_lag, 6),
        "baseline_success_rate": round(
            float(np.mean([r.kept and r.lag_px <= tol_px for r in base])), 4
        ),
        "lag_ratio": round(lag / base_lag, 5) if base_lag > 0 else None,
        "tracking_rms_ratio": round(rms / base_rms, 5) if base_rms > 0 else None,
    }
