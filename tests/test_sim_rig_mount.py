"""The simulated rig's camera mount comes from its arm description only: a hand-eye result
from a real arm (``calibration/camera_mount.yaml``) must not change a simulated run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import picker.paths
from picker.calibration.mount import CameraMount, calibrated_model, save_mount
from picker.rigs.sim import make_rig


def test_sim_rig_ignores_a_calibrated_mount_file(tmp_path: Path, monkeypatch) -> None:
    rig = make_rig(None, 1)
    urdf = rig.true_model
    q = rig.q_home
    parent = urdf.mount_parent("camera")
    T = np.linalg.inv(urdf.fk(q, parent)) @ urdf.fk(q, "camera")
    T[:3, 3] += [0.02, -0.01, 0.015]  # a real arm's mount, centimetres off the nominal
    mount_file = tmp_path / "camera_mount.yaml"
    save_mount(CameraMount(parent, T), mount_file)
    real_data_path = picker.paths.data_path

    def data_path(domain: str, *parts: str) -> Path:
        if (domain, *parts) == ("calibration", "camera_mount.yaml"):
            return mount_file
        return real_data_path(domain, *parts)

    monkeypatch.setattr(picker.paths, "data_path", data_path)
    # the file is there, where the real rig looks for it
    moved = calibrated_model(urdf).fk(q, "camera")[:3, 3] - urdf.fk(q, "camera")[:3, 3]
    assert np.linalg.norm(moved) > 0.01
    sim = make_rig(None, 1)
    np.testing.assert_allclose(sim.model.fk(q, "camera"), urdf.fk(q, "camera"), atol=1e-12)
    np.testing.assert_allclose(sim.model.fk(q, "camera"), sim.true_model.fk(q, "camera"))
