"""Names the docstring examples under picker/ may use without importing them
(``pytest --doctest-modules picker``, run by ``make test``)."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _doctest_names(doctest_namespace: dict) -> None:
    from picker.camera import load_camera, sim_camera
    from picker.paths import data_path
    from picker.sim.scene import load_scene

    doctest_namespace.update(
        np=np, data_path=data_path, sim_camera=sim_camera, load_camera=load_camera,
        load_scene=load_scene,
    )  # fmt: skip
