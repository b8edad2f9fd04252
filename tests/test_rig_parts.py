"""``rig_parts`` then ``open_rig``: a rig no file describes, built by the one builder.

The benchmarks (perturbed beliefs, a drawn scene) and bring-up's joints step (the limp arm)
change the nominal parts ``rig_parts`` gives and open them with ``open_rig``; these tests
hold that path to the rig a rig spec opens and to the changes reaching the right side
(the controller's beliefs, or the simulated hardware).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from picker.bench.trials import BENCH_PERTURBATION, perturbed_models
from picker.rigs.checks import rig_parts
from picker.rigs.open import open_rig, open_sim_rig
from picker.rigs.spec import RigSpec
from picker.sim.truth import ServoTruth, Truth


def _blocks(rig) -> list[tuple]:
    return [(b.label, tuple(np.round(b.T_world_block[:3, 3], 9))) for b in rig.world.blocks]


# --- smoke: the nominal parts open the rig a spec without files opens ---------------------


@pytest.mark.parametrize("arm", ["arm4", "arm5"])
def test_nominal_parts_open_the_specs_rig(arm: str) -> None:
    spec = RigSpec(None, "sim")
    with open_sim_rig(rig_parts("sim", seed=5, arm=arm)) as a:
        assert a.servo_map.path.name == f"{arm}.toml"
        if arm == "arm4":
            with open_sim_rig(spec, 5) as b:
                assert _blocks(a) == _blocks(b)
                np.testing.assert_array_equal(a.q_home, b.q_home)
                np.testing.assert_array_equal(a.camera_model.K, b.camera_model.K)
        assert a.truth is None


# --- correctness: each change reaches its side ----------------------------------------------


def test_perturbed_beliefs_reach_the_controller_not_the_hardware() -> None:
    parts = rig_parts("sim", seed=2)
    assert parts.camera_model is not None
    model, camera = perturbed_models(
        parts.model, parts.camera_model, BENCH_PERTURBATION, np.random.default_rng(0)
    )
    assert not np.allclose(camera.K, parts.camera_model.K)  # the draw changed something
    with open_sim_rig(replace(parts, model=model, camera_model=camera)) as rig:
        assert rig.model is model and rig.camera_model is camera
        q = rig.q_home
        true_cam = rig.true_model.fk(q, "camera")
        np.testing.assert_allclose(true_cam, parts.model.fk(q, "camera"), atol=1e-12)
        assert not np.allclose(rig.model.fk(q, "camera"), true_cam, atol=1e-6)
        np.testing.assert_array_equal(rig.camera.model.K, parts.camera_model.K)


def test_a_truth_reaches_the_simulated_servos() -> None:
    """A horn one spline off (40 ticks on the waist): the encoder reads the true angle plus
    40 ticks through the drawn map."""
    parts = rig_parts("sim", seed=1)
    waist = parts.servo_map.joints[0]
    truth = Truth("test: waist one spline off", servos=(ServoTruth(waist.name, offset_ticks=40),))
    with open_sim_rig(replace(parts, truth=truth)) as rig:
        err = rig.arm.read_positions()[0] - rig.arm.q_true[0]
        assert err == pytest.approx(40 * waist.tick_rad, abs=waist.tick_rad)


def test_a_drawn_scene_is_the_one_simulated() -> None:
    from picker.paths import default_scene_path
    from picker.sim.scene import load_scene

    scene = load_scene(default_scene_path())
    one = replace(scene, block_count=(1, 1))
    with open_sim_rig(rig_parts("sim", one, seed=3)) as rig:
        assert len(rig.world.blocks) == 1 and rig.scene is one


# --- edge cases --------------------------------------------------------------------------------


def test_the_real_arm_has_no_parts_from_memory() -> None:
    with pytest.raises(ValueError, match="backend 'real': sim or hil"):
        rig_parts("real")


def test_open_sim_rig_refuses_hil_parts() -> None:
    from picker.errors import ConfigError

    with pytest.raises(ConfigError, match="hil: this runs on the simulator only"):
        open_sim_rig(rig_parts("hil"))


def test_hil_parts_open_the_emulated_bus() -> None:
    from picker.rigs.hil import HilRig

    with open_rig(rig_parts("hil", seed=1)) as rig:
        assert isinstance(rig, HilRig)
        assert rig.emulator.port and rig.arm.read_positions().shape == (4,)
