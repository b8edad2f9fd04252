"""The alignment on a moving table: the tracking law servos all the way in (no fine phase), so
measurement noise must not drive the 4-joint arm along its nearly blind joint direction
(shoulder, elbow and wrist pitch together: the image hardly moves); it did, at the servo's
damping, and an alignment on the turntable timed out (arm4, seed 1, fish-2)."""

from __future__ import annotations

import numpy as np

from picker.paths import data_path
from picker.rigs.sim import make_rig
from picker.sim.scene import load_scene
from picker.task.alignment import task_align_config
from picker.task.config import Table, TaskConfig
from picker.task.moving import tracking_config, tracking_law
from picker.visual_servo.align import Aligner
from picker.visual_servo.features import PointFeatures

#: arm4's joints when the alignment on fish-2 (sim/turntable.toml, bench pick seed 1) began.
Q_FISH2 = np.array([0.0261, 0.2516, -0.3605, 1.6843])


def _tracking_aligner() -> Aligner:
    scene = load_scene(data_path("sim", "turntable.toml"))
    table, cfg = Table.from_scene(scene), TaskConfig()
    rig = make_rig(scene, seed=1, arm="arm4", randomize_lighting=False)
    return Aligner.from_rig(rig, tracking_config(task_align_config(table, cfg), cfg))


def test_the_tracking_law_does_not_drive_noise_along_the_arms_blind_direction() -> None:
    """At s* (a 21 mm square 0.2 m straight below the camera), features seen with 0.3 px of
    noise: the tracking law's joint commands stay a small part of the velocity limit (at
    the servo's damping, 0.001, they were at the limit along the blind direction)."""
    aligner = _tracking_aligner()
    law = tracking_law(aligner)
    h, Z = aligner.side / 2, 0.2
    square = np.array([[-h, -h], [h, -h], [h, h], [-h, h]]) / Z
    law.reset(PointFeatures(square, np.full(4, Z)))
    rng = np.random.default_rng(0)
    sigma = 0.3 / aligner.camera_model.fx  # 0.3 px in normalized coordinates
    q = Q_FISH2.copy()
    peak = np.zeros(4)
    for _ in range(60):  # 2 s at 30 Hz, the arm held at Q_FISH2
        xy = square + rng.normal(0.0, sigma, square.shape)
        q_dot = law.command(PointFeatures(xy, np.full(4, Z)), q, np.zeros(4), q_cmd=q)
        peak = np.maximum(peak, np.abs(q_dot))
    assert np.all(peak < 0.25 * aligner.qdot_max), (peak, aligner.qdot_max)
