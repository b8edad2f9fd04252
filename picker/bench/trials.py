"""Alignment trials on the simulated rig, with the controller's models perturbed.

Used by ``picker servo align --sim`` and ``picker bench align``. The controller never sees
ground truth; it is read here only to score a trial: the final RMS error is measured on
the renderer's true fiducial centres against s* (true alignment, not the noisy measurement).
This is where sensor noise enters (the aligner's ``measure`` hook) and where each control
cycle is timed (:class:`TimedAligner`); the aligner itself does neither.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from picker.camera import CameraModel
from picker.dynamixel.servo_map import ServoMap
from picker.geometry import exp_twist
from picker.interfaces import Frame
from picker.kinematics import ArmModel
from picker.paths import default_scene_path
from picker.rigs.checks import CheckedRig, rig_parts
from picker.rigs.open import open_sim_rig
from picker.rigs.sim import SimRig
from picker.sim.render import FrameTruth
from picker.sim.scene import Scene, load_scene
from picker.sim.truth import Truth
from picker.visual_servo.align import (
    AlignConfig,
    Aligner,
    AlignResult,
    fiducial_square_side,
)
from picker.visual_servo.features import rms_distance


@dataclass(frozen=True)
class Perturbation:
    """How far the controller's models are from the truth (each drawn uniformly up to)."""

    intrinsics: float = 0.0  # relative error of fx, fy, cx, cy
    mount_m: float = 0.0  # camera mount translation error [m]
    mount_rad: float = 0.0  # camera mount rotation error [rad]


BENCH_PERTURBATION = Perturbation(intrinsics=0.03, mount_m=0.003, mount_rad=math.radians(2.0))


def perturbed_models(
    model: ArmModel, camera: CameraModel, p: Perturbation, rng: np.random.Generator
) -> tuple[ArmModel, CameraModel]:
    """The controller's beliefs: a camera model and a camera mount off by up to ``p``."""
    K = camera.K.copy()
    # One focal scale for fx and fy: calibration pins the aspect ratio far better than the
    # focal length, and with independent errors s* (a square drawn with the wrong aspect)
    # would be a shape no camera pose can show. The principal point errs on its own.
    K[:2, :2] *= 1.0 + rng.uniform(-p.intrinsics, p.intrinsics)
    for i in (0, 1):
        K[i, 2] *= 1.0 + rng.uniform(-p.intrinsics, p.intrinsics)
    cam = CameraModel(K, camera.dist.copy(), camera.width, camera.height)

    def direction() -> np.ndarray:
        v = rng.normal(size=3)
        return v / np.linalg.norm(v)

    xi = np.concatenate(
        [direction() * rng.uniform(0, p.mount_m), direction() * rng.uniform(0, p.mount_rad)]
    )
    return model.with_frame_offset("camera", exp_twist(xi)), cam


def with_perturbed_beliefs(
    parts: CheckedRig, p: Perturbation, rng: np.random.Generator
) -> CheckedRig:
    """``parts`` (:func:`~picker.rigs.checks.rig_parts`) with the controller believing
    the arm and camera models :func:`perturbed_models` draws; the hardware unchanged."""
    assert parts.camera_model is not None  # rig_parts fills in the simulated camera's
    model, camera = perturbed_models(parts.model, parts.camera_model, p, rng)
    return replace(parts, model=model, camera_model=camera)


def scene_square_side(scene: Scene) -> float:
    """The scene's fiducial square: distance between adjacent fiducial centres [m]."""
    return fiducial_square_side(scene.block_side, scene.fiducial_side, scene.fiducial_inset)


def align_config(scene: str | Path | Scene | None = None, **options: Any) -> AlignConfig:
    """The alignment parameters for ``scene``'s blocks (default ``sim/default.toml``):
    ``square_side`` from the scene, the rest from ``options`` or the defaults."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene if scene is not None else default_scene_path())
    return AlignConfig(square_side=scene_square_side(scene), **options)


@dataclass
class Trial:
    """One alignment trial and its score on the truth.

    Attributes:
        true_final_rms_px: the true fiducial centres at the end against the final s*.
        true_final_rms_modelled_px: ... against s* before the fine phase took the shape the
            arm can show from the image (``AlignResult.s_star_modelled_px``).
    """

    result: AlignResult
    true_final_rms_px: float
    block_label: str
    rig: SimRig
    cycle_s: list[float]
    true_final_rms_modelled_px: float


def _gt_mapping(truth: FrameTruth, corners_px: np.ndarray) -> tuple[int, np.ndarray]:
    """The block (index in truth.blocks) and fiducial index per tracked corner."""
    best, best_d, best_map = -1, math.inf, np.zeros(4, int)
    for i, b in enumerate(truth.blocks):
        d = np.linalg.norm(corners_px[:, None, :] - b.fiducials_px[None, :, :], axis=-1)
        m = d.argmin(axis=1)
        total = float(d[np.arange(4), m].sum())
        if total < best_d and len(set(m.tolist())) == 4:
            best, best_d, best_map = i, total, m
    return best, best_map


class TimedAligner(Aligner):
    """An aligner whose control cycles are timed: compute only, no render, no wait."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.cycle_s: list[float] = []

    def step(self, frame: Frame) -> AlignResult | None:
        t = time.perf_counter()
        try:
            return super().step(frame)
        finally:
            self.cycle_s.append(time.perf_counter() - t)


def pixel_noise(sigma_px: float, rng: np.random.Generator) -> Callable[[np.ndarray], np.ndarray]:
    """Centroid noise: adds N(0, sigma_px^2) to each measured coordinate."""

    def measure(px: np.ndarray) -> np.ndarray:
        return px + rng.normal(0.0, sigma_px, px.shape) if sigma_px > 0 else px

    return measure


def run_trial(
    seed: int,
    *,
    arm: str | None = None,
    scene: str | Path | Scene | None = None,
    config: AlignConfig | None = None,
    noise_px: float = 0.0,
    perturbation: Perturbation = Perturbation(),
    start_jitter: float = 0.0,
    on_frame: Callable[[Frame, SimRig], None] | None = None,
    desired_px: np.ndarray | None = None,
    truth: Callable[[ServoMap, CameraModel], Truth] | None = None,
    rig: SimRig | None = None,
) -> Trial:
    """Build a rig from ``seed``, perturb the controller, jitter the start pose, align.

    Args:
        scene: scene file or Scene (default ``sim/default.toml``).
        config: the loop's parameters (default :func:`align_config` of the scene); its
            ``square_side`` must be the scene's.
        noise_px: sigma of the centroid noise added to each measurement [px].
        perturbation: the controller's models off the nominal ones by up to this.
        start_jitter: uniform +-range added to each survey joint angle [rad].
        truth: the hardware as built, from the nominal servo map and camera (e.g. a
            :class:`~picker.bench.miscalibration.Miscalibration`'s); default: as drawn.
        rig: the simulated rig to align on, already opened (``servo align --rig``: a rig
            file's, through :func:`picker.rigs.open.open_rig`), in place of one built
            from ``seed``, ``arm``, ``scene`` and ``truth``.

    Raises:
        ValueError: ``config.square_side`` is not the scene's fiducial square.
    """
    rng = np.random.default_rng(seed + 1_000_003)
    built = rig is None
    if rig is None:
        parts = rig_parts("sim", scene, seed, arm=arm)
        if truth is not None:
            assert parts.camera_model is not None  # rig_parts fills in the simulated camera's
            parts = replace(parts, truth=truth(parts.servo_map, parts.camera_model))
        rig = open_sim_rig(parts)
    try:
        return _align_on(
            rig, rng, config, noise_px, perturbation, start_jitter, on_frame, desired_px
        )
    except BaseException:
        if built:  # returned open on success (the caller closes it); closed here on failure
            rig.close()
        raise


def _align_on(
    rig: SimRig,
    rng: np.random.Generator,
    config: AlignConfig | None,
    noise_px: float,
    perturbation: Perturbation,
    start_jitter: float,
    on_frame: Callable[[Frame, SimRig], None] | None,
    desired_px: np.ndarray | None,
) -> Trial:
    """:func:`run_trial` on its rig: perturb the controller, jitter the start, align."""
    if start_jitter > 0:
        q0 = rig.model.clamp(
            rig.q_home + rng.uniform(-start_jitter, start_jitter, rig.q_home.shape)
        )
        rig.arm.set_state(q0)
    # The belief is the nominal models (without a truth, also the hardware's) perturbed.
    rig.model, rig.camera_model = perturbed_models(rig.model, rig.camera_model, perturbation, rng)
    side = scene_square_side(rig.scene)
    cfg = config if config is not None else AlignConfig(square_side=side)
    if not math.isclose(cfg.square_side, side, rel_tol=1e-9):
        raise ValueError(
            f"AlignConfig.square_side {cfg.square_side} m is not the scene's fiducial square "
            f"({side} m, {rig.scene.path})"
        )
    truths: list[FrameTruth] = []

    def record(frame: Frame) -> None:
        if rig.camera.last_truth is not None:
            truths.append(rig.camera.last_truth)
        if on_frame is not None:
            on_frame(frame, rig)

    aligner = TimedAligner.from_rig(rig, cfg, measure=pixel_noise(noise_px, rng), on_frame=record)
    result = aligner.run(desired_px=desired_px)
    assert result.corner_identity is not None
    bi, mapping = _gt_mapping(truths[0], result.corner_identity)
    final_truth = truths[-1].blocks[bi]
    seen = final_truth.fiducials_px[mapping]
    modelled = result.s_star_px if result.s_star_modelled_px is None else result.s_star_modelled_px
    return Trial(
        result, rms_distance(seen, result.s_star_px), final_truth.label, rig, aligner.cycle_s,
        rms_distance(seen, modelled),
    )  # fmt: skip
