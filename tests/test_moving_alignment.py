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


def test_the_tracking_kalman_law_feeds_a_turning_velocity_forward_whole() -> None:
    """A block on a turntable: its image velocity turns, so one coordinate is slow while
    the others are fast. The tracking law feeds all of it forward (the registry's law
    withheld every coordinate under 4 sigma: a lag of (1/lambda) of it); an estimate no
    bigger than its own noise is not fed."""
    law = tracking_law(_tracking_aligner())
    law.reset(PointFeatures(np.zeros((4, 2)), np.full(4, 0.2)))
    q = Q_FISH2.copy()
    for _ in range(2):  # the filter starts on the second frame
        law.command(PointFeatures(np.zeros((4, 2)), np.full(4, 0.2)), q, np.zeros(4), q_cmd=q)
    f = law.filter
    assert f is not None
    sigma = f.velocity_sigma
    turning = np.tile([10.0 * sigma, 0.5 * sigma], 4)  # x fast, y under the 2-sigma gate
    f.x[:, 1] = turning
    assert np.allclose(law.feedforward, turning)
    f.x[:, 1] = np.tile([0.7 * sigma, -0.7 * sigma], 4)  # |w| about sigma sqrt(2N): noise
    assert np.allclose(law.feedforward, 0.0)
