"""``picker bench track``: how closely a law follows a moving target in the free-flying sim.

The scenario (default seed 002's railway, ``sim/scenarios/railway.toml``) is run ``trials``
times, each from a start pose jittered around the scenario's (up to 1 cm and 2 deg, seeded)
and with Gaussian noise on the measured pixels (sigma 0.3 px, as ``bench align``), with the
law asked for; the baseline is the proportional law (``ibvs``) on the same starts and noise.
The errors are measured on the true pixels.
A proportional law lags by about ``(1/lambda) ds/dt`` (seed 004); the figures:

* ``tracking_rms_px``: RMS over the run of the per-point RMS feature error [px] (median of
  the trials);
* ``lag_px``: the steady-state error, the mean per-point RMS error over the last third of
  the run [px] (median of the trials);
* ``success_rate``: trials where no point left the image or the lens model and the
  steady-state error stayed within ``tol_px``;
* ``lag_ratio`` / ``tracking_rms_ratio``: the law's figure over the baseline's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from picker.errors import PickerError
from picker.geometry import exp_twist
from picker.paths import data_path
from picker.visual_servo.scenario import Scenario, load_scenario
from picker.visual_servo.simulator import ServoSimulation

__all__ = ["DEFAULT_SCENARIO", "TrackRun", "bench_track", "track_run"]

DEFAULT_SCENARIO = data_path("sim", "scenarios", "railway.toml")
START_JITTER_M = 0.01
START_JITTER_RAD = math.radians(2.0)
BASELINE_LAW = "ibvs"
BENCH_NOISE_PX = 0.3


@dataclass(frozen=True)
class TrackRun:
    """One tracking run: per-step per-point RMS error [px] and whether it kept the target."""

    error_px: np.ndarray
    kept: bool  # no point left the image or the lens model

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.error_px**2)))

    @property
    def lag_px(self) -> float:
        tail = self.error_px[-max(1, len(self.error_px) // 3) :]
        return float(np.mean(tail))


def track_run(scenario: Scenario, law: str, noise_px: float = 0.0, seed: int = 0) -> TrackRun:
    """Run ``law`` on ``scenario`` to its ``max_steps``, the law seeing pixels with Gaussian
    noise ``noise_px`` [px] (drawn from ``seed``); the true errors of every step."""
    rng = np.random.default_rng(seed)

    def noisy(uv: np.ndarray) -> np.ndarray:
        return uv + rng.normal(0.0, noise_px, uv.shape)

    sim = ServoSimulation(scenario, law, noisy if noise_px > 0 else None)
    n = scenario.points_world.shape[0]
    errors = [step.error_norm / math.sqrt(n) for step in sim.steps()]
    summary = sim.summary
    assert summary is not None
    ok = summary.reason in ("max_steps", "converged") and not summary.left_image
    return TrackRun(np.array(errors if errors else [summary.error_norm]), ok)


def _jittered(scenario: Scenario, rng: np.random.Generator) -> Scenario:
    xi = np.concatenate(
        [rng.uniform(-1, 1, 3) * START_JITTER_M, rng.uniform(-1, 1, 3) * START_JITTER_RAD]
    )
    return replace(scenario, T_world_camera_start=scenario.T_world_camera_start @ exp_twist(xi))


def _scenario(path: str | Path | None, speed: float | None, ki: float | None) -> Scenario:
    sc = load_scenario(path or DEFAULT_SCENARIO)
    if not sc.target.moving:
        raise PickerError(f"{sc.path}: the target stands still (no [target] motion to track)")
    if speed is not None:
        sc = replace(sc, target=sc.target.with_speed(speed, sc.points_world))
    return sc if ki is None else replace(sc, ki=ki)


def bench_track(
    law: str,
    *,
    speed: float | None = None,
    ki: float | None = None,
    trials: int = 5,
    seed: int = 0,
    scenario: str | Path | None = None,
    tol_px: float = 1.0,
    noise_px: float = BENCH_NOISE_PX,
) -> dict[str, Any]:
    """The figures of ``law`` and of the proportional baseline (module docstring).

    Args:
        law: a registered law name.
        speed: the target's speed [m/s] (its path kept; default: the scenario's).
        ki: the integral law's mu [1/s^2] (default: the scenario's).
        trials: start poses to run from.
        seed: of the start-pose jitter.
        scenario: the scenario file (default: the railway).
        tol_px: steady-state error a successful trial stays within [px].
        noise_px: sigma of the pixel noise [px].
    """
    sc = _scenario(scenario, speed, ki)
    rng = np.random.default_rng(seed)
    starts = [_jittered(sc, rng) for _ in range(trials)]
    runs = [track_run(s, law, noise_px, seed + i) for i, s in enumerate(starts)]
    base = [track_run(s, BASELINE_LAW, noise_px, seed + i) for i, s in enumerate(starts)]

    def med(values: list[float]) -> float:
        return float(np.median(values))

    lag, rms = med([r.lag_px for r in runs]), med([r.rms_px for r in runs])
    base_lag, base_rms = med([r.lag_px for r in base]), med([r.rms_px for r in base])
    ok = [r.kept and r.lag_px <= tol_px for r in runs]
    return {
        "scenario": sc.path.name,
        "law": law,
        "speed_m_s": round(sc.target.speed(sc.points_world), 4),
        "ki": sc.ki if law == "pi" else None,
        "trials": trials,
        "duration_s": round(sc.max_steps * sc.dt, 3),
        "tracking_rms_px": round(rms, 4),
        "lag_px": round(lag, 6),
        "success_rate": round(float(np.mean(ok)), 4),
        "tol_px": tol_px,
        "pixel_noise_px": noise_px,
        "baseline": f"{BASELINE_LAW} (proportional, lambda = the scenario's gain), same starts",
        "baseline_tracking_rms_px": round(base_rms, 4),
        "baseline_lag_px": round(base_lag, 6),
        "lag_ratio": round(lag / base_lag, 5) if base_lag > 0 else None,
        "tracking_rms_ratio": round(rms / base_rms, 5) if base_rms > 0 else None,
    }
