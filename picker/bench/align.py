"""``picker bench align`` and ``picker bench loop``: alignment accuracy and control-cycle time.

``bench align --miscalibrate F`` builds the simulated hardware off the controller's
calibration instead of perturbing the controller's models a little: focal length (fx, fy
times ``1 +- F``, one sign), distortion (k1, k2 times ``1 +- F``, another sign), the camera
mount (``10 F`` mm and ``10 F`` deg, random directions) and each joint's zero (``10 F`` deg,
random sign, whole ticks), drawn per trial (:mod:`picker.bench.miscalibration`); the JSON's
``miscalibration`` names the magnitudes.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from dataclasses import asdict
from functools import partial

import numpy as np

from picker.bench.baseline import hsv_components_ms
from picker.bench.miscalibration import Miscalibration, miscalibration_rng
from picker.bench.trials import (
    BENCH_PERTURBATION,
    Perturbation,
    Trial,
    align_config,
    run_trial,
)
from picker.visual_servo.align import AlignConfig, AlignError
from picker.visual_servo.fine_phase import PHASES, phase_durations
from picker.visual_servo.law_registry import LAW_NAMES

BENCH_NOISE_PX = 0.3
BENCH_START_JITTER = 0.08  # rad, per joint, around the survey pose


def phase_medians(phases: list[dict[str, float]]) -> dict[str, float] | None:
    """Median time [s] in each phase over the aligned trials (coarse: servoing on the first
    plan of s*; servo: on the replanned s*; fine: tick steps at rest); None without any."""
    if not phases:
        return None
    return {k: round(float(np.median([p[k] for p in phases])), 3) for k in PHASES}


def bench_align(
    trials: int = 200,
    seed: int = 0,
    arm: str | None = None,
    progress: bool = True,
    law: str = LAW_NAMES[0],
    miscalibrate: float | None = None,
) -> dict:
    """Random worlds and start poses, noisy pixels, perturbed controller models; the servo
    phase runs ``law`` (a registry name).

    Each trial: a world from seed ``seed + i``; the start pose jittered around the survey
    pose; centroid noise sigma 0.3 px; the controller's focal length and principal point
    off by up to 3 % and its camera mount by up to 3 mm / 2 deg, or, with ``miscalibrate``
    F, the hardware built off the controller's nominal calibration by F (module
    docstring). Success: the loop declares convergence within 10 sim seconds without
    losing the block. The final RMS error is measured on the renderer's true fiducial
    centres against s*: the final one (``final_rms_px_*``), whose shape the fine phase took
    from the image where no joint motion can change it, and the one the models drew
    (``final_rms_px_modelled_*``: the same, less that step; see
    :func:`~picker.visual_servo.desired.with_shape_the_arm_can_show`).
    """
    cfg = align_config(law=law)  # the default scene's blocks
    mis = Miscalibration(miscalibrate) if miscalibrate is not None else None
    perturbation = BENCH_PERTURBATION if mis is None else Perturbation()
    ok: list[bool] = []
    rms, conv = [], []  # final true RMS [px] of every trial; time to aligned [s]
    rms_modelled = []  # ... against s* as the models drew it
    phases: list[dict[str, float]] = []
    failed: list[int] = []
    reasons: Counter[str] = Counter()
    for i in range(trials):
        try:
            tr = bench_trial(seed + i, arm, cfg, perturbation, mis)
        except AlignError as e:  # no block in view, or none the arm can align on
            ok.append(False)
            reasons[str(e).split(":")[0]] += 1
            failed.append(seed + i)
            continue
        ok.append(tr.result.converged)
        rms.append(tr.true_final_rms_px)
        rms_modelled.append(tr.true_final_rms_modelled_px)
        if tr.result.converged:
            conv.append(tr.result.duration_s)
            phases.append(phase_durations(tr.result))
        else:
            reasons[tr.result.outcome.value] += 1
            failed.append(seed + i)
        if progress:
            print(
                f"\rbench align: trial {i + 1}/{trials}, success {np.mean(ok):.1%}",
                end="",
                file=sys.stderr,
            )
    if progress:
        print(file=sys.stderr)
    return {
        "arm": arm or "arm4",
        "law": law,
        "trials": trials,
        "success_rate": round(float(np.mean(ok)), 4),
        **_error_stats("final_rms_px", rms),
        **_error_stats("final_rms_px_modelled", rms_modelled),
        "converge_s_median": round(float(np.median(conv)), 3) if conv else None,
        "phase_s_median": phase_medians(phases),
        "failures": dict(reasons),
        # each reruns alone: picker servo align --sim --seed N --arm A --perturb --noise 0.3
        # --start-jitter 0.08 --law L (--miscalibrate F in place of --perturb)
        "failed_seeds": failed,
        "pixel_noise_px": BENCH_NOISE_PX,
        "perturbation": {k: round(v, 5) for k, v in asdict(perturbation).items()},
        "miscalibration": None if mis is None else mis.as_dict(),
        "desired_height_m": cfg.height,
        "desired_height_no_roll_m": cfg.yaw_free_height,
    }


def bench_trial(
    seed: int,
    arm: str | None,
    cfg: AlignConfig,
    p: Perturbation = BENCH_PERTURBATION,
    mis: Miscalibration | None = None,
) -> Trial:
    """One of bench align's trials (``servo align --sim --perturb --noise 0.3
    --start-jitter 0.08`` reruns it): the controller's models perturbed by ``p``, or the
    hardware built off them by ``mis`` (``p`` then none)."""
    truth = None if mis is None else partial(mis.truth, rng=miscalibration_rng(seed))
    return run_trial(
        seed, arm=arm, config=cfg, noise_px=BENCH_NOISE_PX, perturbation=p,
        start_jitter=BENCH_START_JITTER, truth=truth,
    )  # fmt: skip


def _error_stats(name: str, errors: list[float]) -> dict[str, float]:
    """``{name}_median`` and ``{name}_p95`` of the finite ``errors`` [px], 4 decimals."""
    finite = np.array([r for r in errors if math.isfinite(r)])
    return {
        f"{name}_median": round(float(np.median(finite)), 4),
        f"{name}_p95": round(float(np.percentile(finite, 95)), 4),
    }


def bench_loop(trials: int = 3, seed: int = 0, arm: str | None = None) -> dict:
    """Per-cycle compute time of the alignment loop on 640x480 frames.

    A cycle is: fiducial extraction in the tracked square's ROI, tracking, normalisation,
    IPPE depth, interaction matrix, joint-space IBVS and the arm command. Rendering the
    simulated frame and the simulated wait are not part of it. The baseline, on every
    fifth frame of the same runs: one full-frame HSV threshold + connected components
    (``cycle_ratio`` = cycle median / baseline median).
    """
    cycles: list[float] = []
    frames: list[np.ndarray] = []

    def keep(frame, rig) -> None:
        if frame.index % 5 == 0:
            frames.append(frame.image)

    for i in range(trials):
        tr = run_trial(
            seed + i,
            arm=arm,
            noise_px=BENCH_NOISE_PX,
            start_jitter=BENCH_START_JITTER,
            on_frame=keep,
        )
        cycles += tr.cycle_s
    ms = np.array(cycles) * 1e3
    base = float(np.median(hsv_components_ms(frames, repeats=3)))
    return {
        "arm": arm or "arm4",
        "cycles": int(ms.size),
        "cycle_ms_median": round(float(np.median(ms)), 3),
        "cycle_ms_p99": round(float(np.percentile(ms, 99)), 3),
        "baseline_ms_median": round(base, 3),
        "cycle_ratio": round(float(np.median(ms)) / base, 3),
        "baseline": "full-frame HSV threshold + connected components, same frames",
    }
